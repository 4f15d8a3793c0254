//! `report`: the paper's Section IV reproduced (`paper`), one daemon run scored against the
//! simulator's truth (`evaluate`), and every built-in scenario over a sweep of seeds, through
//! the real `sim-bus` and `estimatord` binaries (`sweep`), random stops (`montecarlo`), and
//! sensor faults on both (`faults`, `montecarlo --fault`).

use std::path::{Path, PathBuf};
use std::process::Command as Process;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use observer::Surface;
use report::evaluation::{ESTIMATORS, Evaluation, evaluate};
use report::montecarlo::faults::SensorFault;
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
        /// Noise seed of the run that is tabled and plotted.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Also table the mean over seeds 1..=N.
        #[arg(long, default_value_t = 5)]
        seeds: u64,
    },
    /// Score one `estimatord replay` output log against a `sim-bus --truth` CSV.
    Evaluate {
        /// The truth CSV.
        #[arg(long)]
        truth: PathBuf,
        /// The daemon's output log (candump -L).
        #[arg(long)]
        log: PathBuf,
        /// Write estimate and error plots here.
        #[arg(long)]
        plots: Option<PathBuf>,
        /// Name used in titles and file names.
        #[arg(long, default_value = "run")]
        name: String,
    },
    /// Every built-in scenario (or those named) over seeds, through sim-bus and estimatord.
    Sweep(SweepArgs),
    /// Random stops (issue 12) through estimatord design, sim-bus and estimatord replay.
    Montecarlo(MontecarloArgs),
    /// Sensor faults (issue 16): every fault kind on the built-in scenarios and on a Monte
    /// Carlo subset, each subject also run without the fault; one markdown table.
    Faults(FaultsArgs),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Paper { out, seed, seeds } => paper(&out, seed, seeds),
        Command::Evaluate {
            truth,
            log,
            plots,
            name,
        } => {
            let db = dbc::Database::builtin()?;
            let eval = evaluate(&db, &read(&truth)?, &read(&log)?)?;
            print!("{}", eval_table(&name, &eval));
            if let Some(dir) = plots {
                eval_plots(&dir, &name, &eval)?;
            }
            Ok(())
        }
        Command::Sweep(args) => sweep(&args),
        Command::Montecarlo(args) => montecarlo(&args),
        Command::Faults(args) => faults(&args),
    }
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

fn eval_table(name: &str, eval: &Evaluation) -> String {
    let mut out = format!("{name}: {} braking samples\n", eval.rows);
    out.push_str("| estimator | v RMSE (m/s) | v max abs (m/s) | v final (m/s) | outputs |\n");
    out.push_str("|---|---|---|---|---|\n");
    for (est, stats, n) in &eval.stats {
        out.push_str(&format!(
            "| {est} | {:.4} | {:.4} | {:+.4} | {n} |\n",
            stats.rmse, stats.max_abs, stats.final_error
        ));
    }
    let p = &eval.primary;
    let dash = || "–".to_owned();
    out.push_str(&format!(
        "primary: valid {:.1} % of the braking phase, max |error| while valid {}, 3σ coverage {}, median σ {}\n",
        100.0 * p.valid_share(),
        p.max_abs_valid.map_or_else(dash, |e| format!("{e:.4} m/s")),
        p.coverage_3sigma().map_or_else(dash, |c| format!("{:.1} %", 100.0 * c)),
        p.median_stddev.map_or_else(dash, |s| format!("{s:.4} m/s")),
    ));
    out
}

fn eval_plots(dir: &Path, name: &str, eval: &Evaluation) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut estimates = vec![Series {
        label: "true v",
        points: eval.truth.clone(),
    }];
    let mut errors = Vec::new();
    let truth: std::collections::BTreeMap<i64, f64> = eval
        .truth
        .iter()
        .map(|(t, v)| ((t * 1e6).round() as i64, *v))
        .collect();
    for (est, points) in &eval.series {
        estimates.push(Series {
            label: est,
            points: points.clone(),
        });
        errors.push(Series {
            label: est,
            points: points
                .iter()
                .filter_map(|(t, e)| truth.get(&((t * 1e6).round() as i64)).map(|v| (*t, e - v)))
                .collect(),
        });
    }
    line_chart(
        &dir.join(format!("{name}_estimates.png")),
        &format!("{name}: estimated vehicle speed (daemon output)"),
        "time since brake onset (s)",
        "speed (m/s)",
        &estimates,
    )?;
    line_chart(
        &dir.join(format!("{name}_errors.png")),
        &format!("{name}: speed error (daemon output)"),
        "time since brake onset (s)",
        "v̂ − v (m/s)",
        &errors,
    )?;
    Ok(())
}

#[derive(Debug, clap::Args)]
struct SweepArgs {
    /// Daemon config (its outputs.comparison must be on).
    #[arg(long, default_value = "report/eval.toml")]
    config: PathBuf,
    /// Seeds 1..=N.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Only these scenarios (default: all built-in).
    #[arg(long = "scenario")]
    scenarios: Vec<String>,
    /// The simulator binary.
    #[arg(long, default_value = "target/release/sim-bus")]
    sim_bus: PathBuf,
    /// The daemon binary.
    #[arg(long, default_value = "target/release/estimatord")]
    estimatord: PathBuf,
    /// Scratch directory for logs and truth files.
    #[arg(long, default_value = "out/sweep")]
    work: PathBuf,
    /// Write plots of seed 1 of every scenario here.
    #[arg(long)]
    plots: Option<PathBuf>,
}

fn run_checked(cmd: &mut Process) -> Result<String> {
    let out = cmd
        .output()
        .with_context(|| format!("starting {:?}", cmd.get_program()))?;
    anyhow::ensure!(
        out.status.success(),
        "{:?} failed ({}): {}",
        cmd,
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn sweep(args: &SweepArgs) -> Result<()> {
    std::fs::create_dir_all(&args.work)?;
    let db = dbc::Database::builtin()?;
    let scenarios: Vec<String> = if args.scenarios.is_empty() {
        run_checked(Process::new(&args.sim_bus).arg("list"))?
            .lines()
            .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
            .collect()
    } else {
        args.scenarios.clone()
    };
    println!(
        "RMSE and max |error| of v (m/s) over the braking phase, daemon output frames, seeds 1..={}",
        args.seeds
    );
    println!(
        "| scenario | {} | primary / best comparison | primary max \\|error\\| while valid (worst seed) | primary valid share (worst seed) | primary 3σ coverage (worst seed) |",
        ESTIMATORS
            .iter()
            .map(|e| format!("{e} RMSE (worst seed) / max"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|{}---|---|---|---|", "---|".repeat(ESTIMATORS.len()));
    for scenario in &scenarios {
        // Per estimator: (sum of RMSE, worst RMSE, worst max).
        let mut acc = vec![(0.0, 0.0f64, 0.0f64, 0u64); ESTIMATORS.len()];
        let mut worst_ratio = 0.0f64;
        // The primary's validity over the seeds: worst max |error| while valid (None once a
        // seed is never valid), worst valid share, worst 3σ coverage (None once a seed has no σ).
        let mut worst_valid_error = Some(0.0f64);
        let mut worst_valid_share = 1.0f64;
        let mut worst_coverage = Some(1.0f64);
        // A scenario may be a file path: name the scratch files after its stem.
        let stem = Path::new(scenario)
            .file_stem()
            .map_or_else(|| scenario.clone(), |s| s.to_string_lossy().into_owned());
        for seed in 1..=args.seeds {
            let log = args.work.join(format!("{stem}-{seed}.log"));
            let truth = args.work.join(format!("{stem}-{seed}.csv"));
            let out = args.work.join(format!("{stem}-{seed}.out.log"));
            run_checked(
                Process::new(&args.sim_bus)
                    .args(["run", "--scenario", scenario, "--seed", &seed.to_string()])
                    .arg("--bus")
                    .arg(format!("log:{}", log.display()))
                    .arg("--truth")
                    .arg(&truth),
            )?;
            run_checked(
                Process::new(&args.estimatord)
                    .arg("replay")
                    .arg("--config")
                    .arg(&args.config)
                    .arg("--input")
                    .arg(&log)
                    .arg("--output")
                    .arg(&out),
            )?;
            let eval = evaluate(&db, &read(&truth)?, &read(&out)?)?;
            let rmse_of = |name: &str| {
                eval.stats
                    .iter()
                    .find(|(e, _, _)| *e == name)
                    .map(|(_, s, _)| s.rmse)
            };
            if let Some(primary) = rmse_of("primary") {
                let best = ["linear", "nonlinear", "ekf"]
                    .iter()
                    .filter_map(|n| rmse_of(n))
                    .fold(f64::INFINITY, f64::min);
                worst_ratio = worst_ratio.max(primary / best);
            }
            let p = &eval.primary;
            worst_valid_error = worst_valid_error
                .zip(p.max_abs_valid)
                .map(|(a, b)| a.max(b));
            worst_valid_share = worst_valid_share.min(p.valid_share());
            worst_coverage = worst_coverage
                .zip(p.coverage_3sigma())
                .map(|(a, b)| a.min(b));
            for (i, name) in ESTIMATORS.iter().enumerate() {
                if let Some((_, s, _)) = eval.stats.iter().find(|(e, _, _)| e == name) {
                    acc[i].0 += s.rmse;
                    acc[i].1 = acc[i].1.max(s.rmse);
                    acc[i].2 = acc[i].2.max(s.max_abs);
                    acc[i].3 += 1;
                }
            }
            if seed == 1 {
                if let Some(dir) = &args.plots {
                    eval_plots(dir, &stem, &eval)?;
                }
            }
        }
        let cells: Vec<String> = acc
            .iter()
            .map(|(sum, worst, max, n)| {
                if *n == 0 {
                    "–".to_owned()
                } else {
                    format!("{:.3} ({:.3}) / {:.3}", sum / *n as f64, worst, max)
                }
            })
            .collect();
        let dash = || "–".to_owned();
        println!(
            "| {stem} | {} | {:.2} (worst seed) | {} | {:.1} % | {} |",
            cells.join(" | "),
            worst_ratio,
            worst_valid_error.map_or_else(dash, |e| format!("{e:.3}")),
            100.0 * worst_valid_share,
            worst_coverage.map_or_else(dash, |c| format!("{:.1} %", 100.0 * c)),
        );
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
struct MontecarloArgs {
    /// Number of random stops.
    #[arg(long, default_value_t = 100)]
    runs: u64,
    /// Monte Carlo seed: stop i is drawn from ChaCha8 stream i of this seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Add the realism keys (true rolling radius, traction phase, track width, yaw, grade,
    /// pitch, an accelerometer scale error, random frame gaps).
    #[arg(long)]
    realism: bool,
    /// Scratch directory: every run's scenario, config, gains, logs and truth.
    #[arg(long, default_value = "out/montecarlo/work")]
    work: PathBuf,
    /// The worst stops' scenario, config and gains are copied here.
    #[arg(long, default_value = "out/montecarlo/worst")]
    worst: PathBuf,
    /// How many worst stops to list and copy.
    #[arg(long, default_value_t = 5)]
    worst_count: usize,
    /// Runs in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The simulator binary.
    #[arg(long, default_value = "target/release/sim-bus")]
    sim_bus: PathBuf,
    /// The daemon binary.
    #[arg(long, default_value = "target/release/estimatord")]
    estimatord: PathBuf,
    /// Inject this sensor fault (issue 16; repeat for several): accel-reversed (accel_scale
    /// −1), accel-scale (1.15), accel-under-reads (0.97), accel-stuck (frozen from the brake onset, 0.2 s if braked
    /// from the first frame), wheel-scale-low (speed_scale 0.9 on one wheel),
    /// wheel-scale-high (1.1), wheel-stuck (one wheel frozen from the brake onset). Every
    /// stop is then also run without the fault, and the output is the faults table instead
    /// of the summary.
    #[arg(long = "fault", value_name = "KIND")]
    faults: Vec<SensorFault>,
}

fn tools(sim_bus: &Path, estimatord: &Path) -> Result<report::montecarlo::runner::Tools> {
    for bin in [sim_bus, estimatord] {
        anyhow::ensure!(
            bin.is_file(),
            "{} not found (cargo build --release -p sim-bus -p estimatord)",
            bin.display()
        );
    }
    Ok(report::montecarlo::runner::Tools {
        sim_bus: sim_bus.to_path_buf(),
        estimatord: estimatord.to_path_buf(),
    })
}

fn montecarlo(args: &MontecarloArgs) -> Result<()> {
    use report::montecarlo::runner::{copy_inputs, run_all};
    use report::montecarlo::{RunResult, generate, summary, worst};

    std::fs::create_dir_all(&args.work)
        .with_context(|| format!("creating {}", args.work.display()))?;
    let tools = tools(&args.sim_bus, &args.estimatord)?;
    let stops: Vec<_> = (0..args.runs)
        .map(|i| generate(args.seed, i, args.realism))
        .collect();
    if !args.faults.is_empty() {
        use report::montecarlo::faults::Subject;
        let subjects: Vec<Subject> = stops
            .into_iter()
            .map(|s| Subject::Stop(Box::new(s)))
            .collect();
        println!(
            "# Sensor faults on {} Monte Carlo stops, seed {}{}\n",
            args.runs,
            args.seed,
            if args.realism { ", realism" } else { "" }
        );
        return run_faults(&subjects, &args.faults, &tools, &args.work, args.jobs);
    }
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let total = stops.len();
    let records = run_all(&stops, &tools, &args.work, args.jobs, &|r| {
        let n = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        let status = match &r.result {
            RunResult::Scored(o) => format!(
                "RMSE {}",
                o.primary
                    .rmse
                    .map_or_else(|| "–".to_owned(), |e| format!("{e:.3}"))
            ),
            RunResult::DesignFailed(_) => "design failed".to_owned(),
            RunResult::Failed(_) => "FAILED".to_owned(),
        };
        eprintln!("[{n}/{total}] {}: {status}", r.stop.name());
    });
    println!(
        "# Monte Carlo: {} stops, seed {}{}
",
        args.runs,
        args.seed,
        if args.realism { ", realism" } else { "" }
    );
    print!("{}", summary(&records, args.worst_count));
    let worst = worst(&records, args.worst_count);
    if !worst.is_empty() {
        let copied = copy_inputs(&worst, &args.work, &args.worst)
            .with_context(|| format!("copying the worst stops to {}", args.worst.display()))?;
        println!(
            "\nTheir scenario, config and gains are in {}; reproduce one with\n\n```console\n\
             $ {} run --scenario {} --bus log:x.log --truth x.csv\n\
             $ {} replay --config {} --input x.log --output x.out.log\n\
             $ ./target/release/report evaluate --truth x.csv --log x.out.log\n```",
            args.worst.display(),
            args.sim_bus.display(),
            copied
                .first()
                .map_or_else(String::new, |p| p.display().to_string()),
            args.estimatord.display(),
            copied.first().map_or_else(String::new, |p| p
                .with_extension("estimatord.toml")
                .display()
                .to_string()),
        );
    }
    let failed: Vec<_> = records
        .iter()
        .filter(|r| matches!(r.result, RunResult::Failed(_)))
        .collect();
    anyhow::ensure!(
        failed.is_empty(),
        "{} of {} runs failed outside the design (listed above): a generated scenario sim-bus \
         rejects is a generator bug",
        failed.len(),
        records.len()
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
struct FaultsArgs {
    /// Only these fault kinds (repeatable; default all): accel-reversed, accel-scale,
    /// accel-under-reads, accel-stuck, wheel-scale-low, wheel-scale-high, wheel-stuck.
    #[arg(long = "fault", value_name = "KIND")]
    faults: Vec<SensorFault>,
    /// Daemon config for the built-in scenarios (its gains must exist).
    #[arg(long, default_value = "report/eval.toml")]
    config: PathBuf,
    /// Only these scenarios, built-in names or files (default: all built-in).
    #[arg(long = "scenario")]
    scenarios: Vec<String>,
    /// Built-in scenarios over noise seeds 1..=N.
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    /// Monte Carlo stops, each with its own design (0: none).
    #[arg(long, default_value_t = 40)]
    runs: u64,
    /// Monte Carlo seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Monte Carlo stops with the realism keys.
    #[arg(long)]
    realism: bool,
    /// Scratch directory: every run's scenario, config, logs and truth.
    #[arg(long, default_value = "out/faults")]
    work: PathBuf,
    /// Subjects in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The simulator binary.
    #[arg(long, default_value = "target/release/sim-bus")]
    sim_bus: PathBuf,
    /// The daemon binary.
    #[arg(long, default_value = "target/release/estimatord")]
    estimatord: PathBuf,
}

fn faults(args: &FaultsArgs) -> Result<()> {
    use report::montecarlo::faults::Subject;
    use report::montecarlo::generate;

    let tools = tools(&args.sim_bus, &args.estimatord)?;
    let kinds = if args.faults.is_empty() {
        SensorFault::ALL.to_vec()
    } else {
        args.faults.clone()
    };
    let scenarios: Vec<String> = if args.scenarios.is_empty() {
        sim_bus::BUILTIN
            .iter()
            .map(|(n, _)| (*n).to_owned())
            .collect()
    } else {
        args.scenarios.clone()
    };
    let mut subjects: Vec<Subject> = Vec::new();
    for scenario in &scenarios {
        for seed in 1..=args.seeds {
            subjects.push(Subject::Scenario {
                scenario: scenario.clone(),
                seed,
                config: args.config.clone(),
            });
        }
    }
    subjects.extend(
        (0..args.runs).map(|i| Subject::Stop(Box::new(generate(args.seed, i, args.realism)))),
    );
    println!(
        "# Sensor faults: {} scenario(s) × seeds 1..={} with {}; {} Monte Carlo stops, seed {}{}\n",
        scenarios.len(),
        args.seeds,
        args.config.display(),
        args.runs,
        args.seed,
        if args.realism { ", realism" } else { "" }
    );
    run_faults(&subjects, &kinds, &tools, &args.work, args.jobs)
}

/// Runs `subjects` with and without each of `kinds`, prints the table, and fails if a run
/// failed outside `estimatord design`.
fn run_faults(
    subjects: &[report::montecarlo::faults::Subject],
    kinds: &[SensorFault],
    tools: &report::montecarlo::runner::Tools,
    work: &Path,
    jobs: usize,
) -> Result<()> {
    use report::montecarlo::faults::{FaultResult, fault_table, run_subjects};

    std::fs::create_dir_all(work).with_context(|| format!("creating {}", work.display()))?;
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let total = subjects.len();
    let runs = run_subjects(subjects, kinds, tools, work, jobs, &|runs| {
        let n = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        let scored = runs
            .iter()
            .filter(|r| matches!(r.result, FaultResult::Scored(_)))
            .count();
        let name = runs.first().map_or("?", |r| r.name.as_str());
        eprintln!(
            "[{n}/{total}] {name}: {scored} of {} runs scored",
            runs.len()
        );
    });
    print!("{}", fault_table(&runs));
    let failed = runs
        .iter()
        .filter(|r| matches!(r.result, FaultResult::Failed(_)))
        .count();
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} runs failed outside the design (listed above)",
        runs.len()
    );
    Ok(())
}

fn paper(out: &Path, seed: u64, seeds: u64) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // Figure numbers as in the paper: 3-6 dry asphalt, 7-10 wet cobblestone.
    for (surface, first_figure) in [(Surface::DryAsphalt, 3), (Surface::WetCobblestone, 7)] {
        let run = run_surface(surface, seed)?;
        println!("{}", table(&run));
        figures(&run, out, first_figure)?;
        if seeds > 1 {
            let runs = (1..=seeds)
                .map(|s| run_surface(surface, s))
                .collect::<Result<Vec<_>, _>>()?;
            println!("{surface}, mean over seeds 1..={seeds}:");
            println!("| estimator | v RMSE (m/s) | v max abs (m/s) | slip RMSE |");
            println!("|---|---|---|---|");
            for (i, r) in run.runs.iter().enumerate() {
                let mean = |f: &dyn Fn(&report::reproduction::EstimatorRun) -> f64| {
                    runs.iter().map(|x| f(&x.runs[i])).sum::<f64>() / runs.len() as f64
                };
                println!(
                    "| {} | {:.4} | {:.4} | {:.4} |",
                    r.kind,
                    mean(&|e| e.speed.rmse),
                    mean(&|e| e.speed.max_abs),
                    mean(&|e| e.slip.rmse)
                );
            }
            println!();
        }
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
