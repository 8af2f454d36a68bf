//! A picture per skill for `docs/skills/`: on the left a frame of the synthetic human video as
//! the manipulation begins, with the wrist's path through the rest of the clip drawn in that
//! frame's camera (early blue, late red); on the right the simulator's first camera frame of a
//! trial of the same skill, the robot parked before its grasp.
//!
//! ```sh
//! cargo run --release -p zm-ablate --example skill_pictures -- docs/skills
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use image::RgbImage;
use zm_datasets::synth::frame_render::render_plan_frame;
use zm_datasets::synth::{SynthConfig, plan_clip};
use zm_infer::overlay::{OverlayStyle, draw_trajectory};
use zm_robot::eval::sim_trial;
use zm_robot::kinematics::ArmModel;
use zm_robot::robot::Robot;
use zm_robot::sim::SimConfig;
use zm_world::render::camera_effects;
use zm_world::skill::SynthSkill;

fn main() -> Result<()> {
    let out = match std::env::args().nth(1).as_deref() {
        Some("-h" | "--help") | None => {
            bail!("usage: skill_pictures OUT_DIR (writes OUT_DIR/<skill>.png for the nine skills)")
        }
        Some(dir) => PathBuf::from(dir),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    for skill in SynthSkill::ALL {
        let video = video_frame(skill)?;
        let sim = sim_frame(skill)?;
        let (w, h) = video.dimensions();
        let mut panel = RgbImage::new(2 * w + 8, h);
        image::imageops::replace(&mut panel, &video, 0, 0);
        image::imageops::replace(&mut panel, &sim, i64::from(w) + 8, 0);
        let path = out.join(format!("{skill}.png"));
        let tmp = path.with_extension("png.tmp");
        panel
            .save_with_format(&tmp, image::ImageFormat::Png)
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        std::fs::rename(&tmp, &path)?;
        println!("{}", path.display());
    }
    Ok(())
}

/// The clip's frame as the manipulation begins, with the wrist path from there on.
fn video_frame(skill: SynthSkill) -> Result<RgbImage> {
    let config = SynthConfig {
        skills: vec![skill],
        clips: 1,
        seed: 3,
        ..SynthConfig::default()
    };
    let plan = plan_clip(&config, 0)?;
    // The manipulation begins with the first frame of contact.
    let start = plan
        .frames
        .iter()
        .position(|f| f.contact > 0 && f.registered)
        .unwrap_or(0);
    let frame = &plan.frames[start];
    let mut rgb = render_plan_frame(&plan, start)
        .context("the clip has no such frame")?
        .rgb;
    camera_effects(&mut rgb, plan.exposure, plan.frame_seed);
    let wrist = |k: usize| frame.t_cw * plan.frames[k].t_world_wrist;
    let end = plan
        .frames
        .iter()
        .rposition(|f| f.frame <= plan.stop_frame)
        .unwrap_or(plan.frames.len() - 1);
    let path: Vec<_> = (start + 1..=end).step_by(3).map(wrist).collect();
    let style = OverlayStyle::for_image(&rgb);
    Ok(draw_trajectory(
        &rgb,
        &plan.camera,
        &wrist(start),
        &path,
        &style,
    ))
}

/// The sim camera's first frame of a trial of `skill` (Franka, seed 3).
fn sim_frame(skill: SynthSkill) -> Result<RgbImage> {
    let config = SimConfig::new(skill, ArmModel::franka_panda());
    let (mut sim, _) = sim_trial(&config, 3)?;
    Ok(sim.capture()?.rgb)
}
