//! `loci`: the LOCI-rs command-line tool, the composition root of the workspace.
//!
//! Commands: `map build|stats|compose`, `paths`, `run` (flags, or an experiment file: `loci
//! run FILE.lua|FILE.json [--dry-run] [--print-config [lua]]`), `print-config`, `demo`,
//! `simulate`, `fit-sigma`, `extract`, `label`, `matcher pairs|train|eval`, `wag
//! patches|embed|embed-panoramas|calibrate-sim`, `imagery crop|info`, `bench
//! filter|patches|matcher|views|ocr|wag|step`, `plot`, `plugin info|list`, `sweep
//! plan|task|submit|status|merge`, `export-trajectory`, `compare`.
//!
//! The binary is thin: one module per command (`commands`), and the command line's flags (`flags`,
//! parsed) apart from the configuration they make (`flag_config`, resolved against the
//! registry). Every front end of a run (flags, Lua, JSON, the demo, sweep tasks) produces one
//! [`loci_config::ExperimentConfig`], resolved against `loci_registry`'s component registry
//! and run by `loci_run`. Every command writes its outputs atomically and exits with code 1
//! and a message naming the file and the element or row at fault.

mod commands;
mod flag_config;
mod flags;
mod provenance;
mod setup;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// LOCI-rs: city-scale cross-view localization against OpenStreetMap.
#[derive(Parser)]
#[command(name = "loci", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build or inspect landmark maps.
    #[command(subcommand)]
    Map(commands::map::MapCommand),
    /// The learned correspondence classifier: generate pairs, train, evaluate.
    #[command(subcommand)]
    Matcher(commands::matcher::MatcherCommand),
    /// Make evaluation paths (random walks on the road graph, or trajectory windows).
    Paths(commands::paths::PathsArgs),
    /// Run the filter over a path set and write the metrics (`loci run EXPERIMENT.lua|.json
    /// [--dry-run]` runs an experiment file instead; see scripts/README.md).
    Run(Box<flags::RunFlags>),
    /// The live localizer for a robot: JSON lines in (odometry, annotations, panoramas,
    /// reset, checkpoint, estimate), estimates out, over --stdio or --listen (docs/serve.md).
    Serve(Box<commands::serve::ServeArgs>),
    /// The paper's study on the bundled Liechtenstein extract (or any city's PBF), every
    /// observation simulated: `wag`, `wag+coarse`, `loci`, `loci-particles`,
    /// `loci-landmarks-only`, `loci-baseline`, `coarse` and `odometry` on the same paths, with
    /// each method's paired difference from `loci`.
    Demo(commands::demo::DemoArgs),
    /// VLM landmark extraction over panoramas (resumable; appends annotation JSONL).
    Extract(Box<commands::extract::ExtractArgs>),
    /// The VLM teacher: label correspondences between annotations and nearby map bundles
    /// (resumable; appends matcher pairs JSONL).
    Label(Box<commands::label::LabelArgs>),
    /// Write the VLM simulator's annotations for every pose of a path set (annotation JSONL).
    Simulate(Box<commands::simulate::SimulateArgs>),
    /// Fit σ of the landmark likelihood (eq. 5) by half-normal maximum likelihood.
    FitSigma(Box<commands::fit_sigma::FitSigmaArgs>),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(loci_bench::BenchCommand),
    /// The convergence figure (mass within 50/100 m vs distance) of a demo or run summary.
    Plot(commands::plot::PlotArgs),
    /// Print the resolved configuration of an experiment file (Lua script or JSON) as JSON,
    /// or with `--lua` as a Lua script.
    PrintConfig {
        /// The experiment: a Lua script or a JSON configuration.
        experiment: std::path::PathBuf,
        /// Print a Lua script that returns the configuration instead of JSON.
        #[arg(long)]
        lua: bool,
    },
    /// Overhead imagery: `loci imagery crop` renders a north-up crop, `loci imagery info`
    /// describes a GeoTIFF, mosaic, tile folder or VIGOR folder.
    #[command(subcommand)]
    Imagery(commands::imagery::ImageryCommand),
    /// The WAG image expert's inputs: `loci wag patches` lists the patches to embed, `loci wag
    /// embed` embeds a map's overhead imagery, `loci wag embed-panoramas` the panoramas.
    #[command(subcommand)]
    Wag(commands::wag::WagCommand),
    /// Evaluation sweeps on Slurm (or this machine): `plan` experiments into tasks, `submit`
    /// them as a job array, follow their `status`, run one `task`, `merge` the results.
    #[command(subcommand)]
    Sweep(commands::sweep::SweepCommand),
    /// Dynamic plugins (experts, extractors, matchers, filters).
    #[command(subcommand)]
    Plugin(commands::plugin::PluginCommand),
    /// A run's estimated and true trajectories per path, as TUM or KITTI files (evo reads
    /// both).
    ExportTrajectory(commands::export::ExportTrajectoryArgs),
    /// One table (CSV, Markdown, LaTeX) and one overlaid convergence figure across runs,
    /// experiments or seeds.
    Compare(commands::compare::CompareArgs),
}

fn main() -> std::process::ExitCode {
    // `loci run EXPERIMENT.lua|.json [--dry-run]`: an experiment file instead of flags.
    let argv: Vec<std::ffi::OsString> = std::env::args_os().collect();
    if argv.len() >= 3 && argv[1] == "run" && commands::experiment::is_experiment_file(&argv[2]) {
        let a = commands::experiment::ExperimentArgs::parse_from(argv[1..].iter());
        return finish(commands::experiment::run(a));
    }
    // Flags that set one component option take their help from that option's docs.
    let command =
        flag_config::with_option_help(Cli::command(), &loci_registry::Registry::built_in());
    let cli = match Cli::from_arg_matches(&command.get_matches()) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let result = match cli.command {
        Command::Map(c) => commands::map::run(c),
        Command::Matcher(c) => commands::matcher::run(c),
        Command::Paths(a) => commands::paths::run(a),
        Command::Run(a) => commands::run::run(*a),
        Command::Demo(a) => commands::demo::run(a),
        Command::Serve(a) => commands::serve::run(*a),
        Command::FitSigma(a) => commands::fit_sigma::run(*a),
        Command::Simulate(a) => commands::simulate::run(*a),
        Command::Extract(a) => commands::extract::run(*a),
        Command::Label(a) => commands::label::run(*a),
        Command::Bench(c) => loci_bench::run(c).map_err(anyhow::Error::from),
        Command::Plugin(c) => commands::plugin::run(c),
        Command::Sweep(c) => commands::sweep::run(c),
        Command::Wag(c) => commands::wag::run(c),
        Command::Imagery(c) => commands::imagery::run(c),
        Command::Plot(a) => commands::plot::run(a),
        Command::PrintConfig { experiment, lua } => {
            commands::experiment::print_config(&experiment, lua)
        }
        Command::ExportTrajectory(a) => commands::export::run(a),
        Command::Compare(a) => commands::compare::run(a),
    };
    finish(result)
}

/// An error and its causes as one line, `outer: cause: …`, leaving out a cause whose text the
/// message before it already shows (errors that embed their source would otherwise repeat
/// it).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn finish(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            // A sweep task that cannot run as planned exits 2 (see `loci sweep task`).
            if e.downcast_ref::<commands::sweep::Refused>().is_some() {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}
