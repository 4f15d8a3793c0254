//! `report paper`: the paper's Section IV reproduced, with its tables and figures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use observer::Surface;
use report::plot::{Series, line_chart};
use report::reproduction::{SurfaceRun, run_surface, table};

#[derive(Debug, Parser)]
#[command(about = "Error tables and plots for estimatord")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Reproduce Section IV: dry asphalt and wet cobblestone, all four estimators.
    Paper {
        /// Directory for the PNG figures.
        #[arg(long, default_value = "out/paper")]
        out: PathBuf,
        /// Noise seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Paper { out, seed } => paper(&out, seed),
    }
}

fn paper(out: &Path, seed: u64) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // Figure numbers as in the paper: 3-6 dry asphalt, 7-10 wet cobblestone.
    for (surface, first_figure) in [(Surface::DryAsphalt, 3), (Surface::WetCobblestone, 7)] {
        let run = run_surface(surface, seed)?;
        println!("{}", table(&run));
        figures(&run, out, first_figure)?;
    }
    println!("figures written to {}", out.display());
    Ok(())
}

fn figures(run: &SurfaceRun, out: &Path, first: u32) -> Result<()> {
    let name = run.surface.name();
    let r = run.gains.vehicle.wheel_radius_m;
    let t: Vec<f64> = run.samples.iter().map(|s| s.time_s).collect();
    let zip = |ys: Vec<f64>| t.iter().copied().zip(ys).collect::<Vec<_>>();
    let truth = zip(run.samples.iter().map(|s| s.speed_mps).collect());
    let file = |n: u32, what: &str| out.join(format!("fig{n:02}_{name}_{what}.png"));

    line_chart(
        &file(first, "speeds"),
        &format!("Fig. {first}: vehicle speed and wheel linear speed, {name}"),
        "time (s)",
        "speed (m/s)",
        &[
            Series {
                label: "vehicle speed v",
                points: truth.clone(),
            },
            Series {
                label: "wheel linear speed R·ω",
                points: zip(run
                    .samples
                    .iter()
                    .map(|s| s.wheel_speed_radps * r)
                    .collect()),
            },
        ],
    )?;
    line_chart(
        &file(first + 1, "torque"),
        &format!("Fig. {}: braking torque, {name}", first + 1),
        "time (s)",
        "torque (N·m)",
        &[
            Series {
                label: "measured T_b",
                points: zip(run
                    .samples
                    .iter()
                    .map(|s| s.measurement.brake_torque_nm)
                    .collect()),
            },
            Series {
                label: "applied T_b",
                points: zip(run.samples.iter().map(|s| s.brake_torque_nm).collect()),
            },
        ],
    )?;
    let mut estimates = vec![Series {
        label: "true v",
        points: truth.clone(),
    }];
    let mut errors = Vec::new();
    for er in &run.runs {
        let v: Vec<f64> = er.estimates.iter().map(|e| e.speed_mps).collect();
        errors.push(Series {
            label: er.kind.name(),
            points: zip(v
                .iter()
                .zip(&run.samples)
                .map(|(e, s)| e - s.speed_mps)
                .collect()),
        });
        estimates.push(Series {
            label: er.kind.name(),
            points: zip(v),
        });
    }
    line_chart(
        &file(first + 2, "estimates"),
        &format!(
            "Fig. {}: estimated longitudinal velocity, {name}",
            first + 2
        ),
        "time (s)",
        "speed (m/s)",
        &estimates,
    )?;
    line_chart(
        &file(first + 3, "errors"),
        &format!("Fig. {}: velocity estimation error, {name}", first + 3),
        "time (s)",
        "v̂ − v (m/s)",
        &errors,
    )?;
    Ok(())
}
