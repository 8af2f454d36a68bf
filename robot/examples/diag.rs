use std::sync::Arc;
use image::RgbImage;
use zm_datasets::action::{ActionRepr, DEFAULT_CHUNK};
use zm_datasets::pose::Pose;
use zm_datasets::synth::SynthSkill;
use zm_robot::eval::*;
use zm_robot::executor::*;
use zm_robot::frames::Retargeting;
use zm_robot::grasp::*;
use zm_robot::log::EpisodeLog;
use zm_robot::policy::*;
use zm_robot::safety::*;
use zm_robot::sim::*;
use zm_robot::trained_policy::TrainedPolicy;
use zm_robot::robot::Robot;

struct Cmp { a: Arc<TrainedPolicy>, b: Decoded<ScriptedPolicy> }
impl ChunkPolicy for Cmp {
    fn name(&self) -> &str { "cmp" }
    fn predict(&self, c: &RgbImage, g: &RgbImage, p: &Pose) -> Result<Vec<Pose>, PolicyError> {
        let a = self.a.predict(c, g, p)?;
        let b = self.b.predict(c, g, p)?;
        let d = |x: &Pose| x.translation.vector - p.translation.vector;
        for k in [0usize, 4, 9] {
            let (da, db) = (d(&a[k]), d(&b[k]));
            println!("k={k} trained {:+.3} {:+.3} {:+.3} |{:.3}|  scripted {:+.3} {:+.3} {:+.3} |{:.3}| cos {:.2}", da.x, da.y, da.z, da.norm(), db.x, db.y, db.z, db.norm(), da.dot(&db)/(da.norm()*db.norm()));
        }
        let local = |v: nalgebra::Vector3<f64>| (p.rotation.inverse() * v).normalize();
        println!("wrist-frame dir trained {:.2?} scripted {:.2?}", local(d(&a[9])).as_slice(), local(d(&b[9])).as_slice());
        println!("pose {:?} rot {:?}", p.translation.vector.as_slice(), zm_datasets::pose::rotation_vector(&p.rotation).as_slice());
        Ok(a)
    }
}

fn main() {
    let ckpt = std::env::args().nth(1).unwrap();
    let pol = Arc::new(TrainedPolicy::load(std::path::Path::new(&ckpt)).unwrap());
    for seed in 0..4u64 {
        let episode = SimEpisode::new(SynthSkill::SlideOpening, PolicyChoice::Trained(pol.clone()));
        let mut log = EpisodeLog::disabled();
        let config = SimConfig { image_size: episode.image_size, ..SimConfig::new(episode.skill, episode.arm.clone()) };
        let (mut sim, seed) = sim_trial(&config, trial_seed(42, seed as usize)).unwrap();
        let calibration = sim.calibration();
        let gripper = sim.config().gripper;
        let guard = SafetyGuard::new(episode.arm.clone(), SafetyLimits::for_arm(&episode.arm));
        let goal = sim.goal_image().clone();
        let policy = Cmp { a: pol.clone(), b: Decoded(sim.scripted_policy(sim.scripted_step(), DEFAULT_CHUNK, ActionRepr::default())) };
        let sampler = AntipodalSampler::new(gripper, AntipodalParams { seed, ..AntipodalParams::default() });
        let executor = Executor::new(&mut sim, guard, Retargeting::with_default_offset(calibration.t_bc), gripper, &mut log, ExecutorConfig::default());
        let r = executor.run("slide_opening", &HandleLabelAffordance, &sampler, &policy, &goal).unwrap();
        println!("seed {seed}: {:?}", r.outcome);
        if seed == 1 { sim.capture().map(|f| f.rgb.save("/tmp/sim_view.png")).ok(); goal.save("/tmp/sim_goal.png").ok(); }
    }
}
