//! `loci serve`: the live localizer behind the JSON-lines protocol (docs/serve.md) over
//! `--stdio` or `--listen HOST:PORT` — the components of `loci run`'s flags, or of an
//! experiment file given first (its `paths` and `output` are not used).

use crate::flags::{FilterArgs, GridArgs, ObservationArgs, RerunArgs, RunFlags};
use anyhow::{Result, bail};
use clap::Args;
use loci_registry::Registry;
use loci_serve::protocol::{DEFAULT_MAX_ANNOTATIONS, DEFAULT_MAX_LINE_BYTES};
use loci_serve::{CheckpointPolicy, Limits, Template};
use std::path::PathBuf;
use std::sync::Arc;

/// `loci serve`.
#[derive(Args)]
pub struct ServeArgs {
    /// An experiment file (Lua or JSON) whose components to serve; without one the flags
    /// below set them, as for `loci run`.
    pub experiment: Option<PathBuf>,
    /// Map file (`.lmap`); overrides the experiment's.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Serve one session on standard input and output.
    #[arg(long, conflicts_with = "listen")]
    pub stdio: bool,
    /// Serve one session per TCP connection on HOST:PORT (port 0: any free port, printed).
    #[arg(long)]
    pub listen: Option<String>,
    /// Write a checkpoint after every N messages (to `--checkpoint`, else the `--restore`
    /// file): a restarted `loci serve --restore FILE` continues from it exactly. With
    /// `--stdio` only.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<u64>::new().range(1..=1_000_000_000))]
    pub checkpoint_every: Option<u64>,
    /// Where `--checkpoint-every` writes.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Restore this checkpoint before the first message (a session of the same
    /// configuration; with --listen, every connection starts from it).
    #[arg(long)]
    pub restore: Option<PathBuf>,
    /// Longest line accepted, bytes; a longer one is answered with an error and skipped.
    #[arg(long, default_value_t = DEFAULT_MAX_LINE_BYTES, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(64..=1 << 30))]
    pub max_line_bytes: usize,
    /// Most annotations one message may carry.
    #[arg(long, default_value_t = DEFAULT_MAX_ANNOTATIONS, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1_000_000))]
    pub max_annotations: usize,
    #[command(flatten)]
    pub observations: ObservationArgs,
    #[command(flatten)]
    pub filter: FilterArgs,
    #[command(flatten)]
    pub grid: GridArgs,
}

/// Runs the command.
pub fn run(a: ServeArgs) -> Result<()> {
    let (config, registry) = match &a.experiment {
        Some(file) => {
            let e = crate::commands::experiment::load_any(file)?;
            let mut config = e.config;
            if let Some(m) = &a.map {
                config.map = m.clone();
            }
            (config, e.registry)
        }
        None => {
            let Some(map) = a.map.clone() else {
                bail!("give --map (or an experiment file first)");
            };
            let registry = Registry::new(&a.observations.plugins)?;
            let flags = RunFlags {
                map,
                paths: PathBuf::new(),
                output: PathBuf::new(),
                observations: a.observations.clone(),
                filter: a.filter.clone(),
                curve_step_m: loci_config::DEFAULT_CURVE_STEP_M,
                grid: a.grid.clone(),
                rerun: crate::flags::defaults::<RerunArgs>()?,
                allow_simulated_on_recorded: false,
                print_config: None,
            };
            let config = flags.to_config(&registry)?;
            (config, registry)
        }
    };
    if a.checkpoint_every.is_some() && a.listen.is_some() {
        bail!(
            "--checkpoint-every writes one session's checkpoints (--stdio); with --listen each connection is its own session: its client sends `checkpoint` messages"
        );
    }
    if a.checkpoint_every.is_some() && a.checkpoint.is_none() && a.restore.is_none() {
        bail!("--checkpoint-every needs --checkpoint FILE (or --restore FILE to write back to)");
    }
    let limits = Limits {
        max_line_bytes: a.max_line_bytes,
        max_annotations: a.max_annotations,
    };
    let template = Arc::new(Template::build(&config, &registry, limits)?);
    let policy = CheckpointPolicy {
        every: a.checkpoint_every,
        path: a.checkpoint.clone(),
        restore: a.restore.clone(),
    };
    eprintln!(
        "serve: {} cells, {} patches, observations: {}",
        template.grid.len(),
        template.patch_centres_m.len(),
        template
            .observers
            .as_ref()
            .map_or_else(|| "none".to_owned(), |o| o.describe())
    );
    match (&a.listen, a.stdio) {
        (Some(addr), _) => Ok(loci_serve::serve_tcp(template, addr, policy)?),
        (None, true) => {
            let mut session = loci_serve::stream::open_session(&template, &policy)?;
            let stdin = std::io::BufReader::new(std::io::stdin());
            let stdout = std::io::stdout();
            loci_serve::serve_lines(&mut session, stdin, &mut stdout.lock(), &policy)?;
            Ok(())
        }
        (None, false) => bail!("give --stdio or --listen HOST:PORT"),
    }
}
