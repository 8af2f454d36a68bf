//! `zm-ablate`: the paper's ablations in the sim. Trains every policy on synthetic human video,
//! deploys each zero-shot, writes results.{md,json,png} and the commands that re-run every cell.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use zm_ablate::report::{markdown, source_commit, update_readme};
use zm_ablate::{AblateOptions, run_ablation};
use zm_robot::sim::skill_from_task;

/// The paper's ablations in the sim: train every policy on synthetic human video, deploy each
/// zero-shot, write results.{md,json,png} and the commands that re-run every cell. Rerunning in
/// the same --out reuses (and resumes) what is there.
#[derive(Parser)]
#[command(name = "zm-ablate", version)]
struct Cli {
    /// Skills, comma-separated: any of the nine (slide_opening, slide_closing, hinge_opening,
    /// hinge_closing, pouring, picking, placing, cutting, stirring). The paper ablates on
    /// pouring.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "slide_opening,hinge_opening"
    )]
    skills: Vec<String>,
    /// Trials per cell (default 50; 2 with --quick).
    #[arg(long)]
    trials: Option<usize>,
    /// Seed of the synthetic video, the training and the trials.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder: data/, policies/, eval/, results.{md,json,png}.
    #[arg(long, default_value = "out/ablate")]
    out: PathBuf,
    /// Synthetic clips per skill (default 40; 6 with --quick).
    #[arg(long)]
    clips: Option<usize>,
    /// Training epochs per policy (default 2; 1 with --quick).
    #[arg(long)]
    epochs: Option<usize>,
    /// A small smoke version (a few training steps, 2 trials): checks the pipeline runs.
    #[arg(long)]
    quick: bool,
    /// Also replace the "Results" section of this README with the table.
    #[arg(long)]
    readme: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    // A forced ISA the CPU lacks (`ZM_ISA`) is refused here, before any kernel runs.
    if let Err(e) = zm_sgemm::init_isa() {
        eprintln!("error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let skills = cli
        .skills
        .iter()
        .map(|s| skill_from_task(s).map_err(anyhow::Error::from))
        .collect::<Result<Vec<_>>>()?;
    let base = if cli.quick {
        AblateOptions::quick(skills, cli.seed, cli.out)
    } else {
        AblateOptions::full(skills, cli.seed, cli.out)
    };
    let mut options = AblateOptions {
        trials: cli.trials.unwrap_or(base.trials),
        clips: cli.clips.unwrap_or(base.clips),
        ..base
    };
    if let Some(e) = cli.epochs {
        options.budget.epochs = e;
    }
    // The commit is read before the run, so a change made while it runs cannot be credited.
    let commit = match &cli.readme {
        Some(readme) => Some(source_commit(
            readme
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(std::path::Path::new(".")),
        )?),
        None => None,
    };
    let results = run_ablation(&options)?;
    let md = options.out.join("results.md");
    if let Some(readme) = cli.readme {
        let mut regenerate = format!(
            "cargo run --release -p zm-ablate -- --skills {} --trials {} --seed {} --out {}",
            options
                .skills
                .iter()
                .map(|s| s.name())
                .collect::<Vec<_>>()
                .join(","),
            options.trials,
            options.seed,
            options.out.display()
        );
        if cli.quick {
            regenerate.push_str(" --quick");
        }
        regenerate.push_str(&format!(" --readme {}", readme.display()));
        update_readme(
            &readme,
            &results,
            &regenerate,
            commit.as_deref().unwrap_or_default(),
        )?;
    }
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", markdown(&results))?;
    writeln!(stdout, "written: {}", md.display())?;
    Ok(())
}
