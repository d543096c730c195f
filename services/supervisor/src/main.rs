//! `supervisor`: runs the refsense pipeline (`run`), reports on it (`status`), removes stale
//! shared memory (`clean`) and runs the self-contained demo (`demo`).

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use supervisor::config::PipelineConfig;
use supervisor::supervise::{Supervisor, read_status};

#[derive(Debug, Parser)]
#[command(version, about = "Starts and watches the refsense processes")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Start every service of the pipeline and keep them running until SIGTERM/SIGINT.
    Run {
        #[arg(long, default_value = "deploy/pipeline.toml")]
        config: PathBuf,
        /// Per-robot values (`[robot]` table) layered on the pipeline's defaults.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Print one JSON object per service: name, pid, state, restarts, uptime_s.
    Status {
        #[arg(long, default_value = "deploy/pipeline.toml")]
        config: PathBuf,
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Load the pipeline (and robot layer) and print each service as it would start: one JSON
    /// object per service with name, args and env after placeholder substitution.
    Check {
        #[arg(long, default_value = "deploy/pipeline.toml")]
        config: PathBuf,
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Remove iceoryx2 resources left by processes that died.
    Clean,
    /// Run the pipeline on embedded input, print each stage's output and latency, and exit.
    Demo {
        /// Directory of the service binaries (default: beside this binary).
        #[arg(long)]
        bin_dir: Option<PathBuf>,
        /// The league the demo's team and GameController play in: `spl-2025` (v18 packets) or
        /// `hsl-2026` (v19 packets, the kick-off hidden for 10 s).
        #[arg(long, default_value = "spl-2025")]
        league: refsense_spl::League,
    },
}

fn main() -> std::process::ExitCode {
    refsense_cli::init_logging("supervisor");
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("supervisor: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Run { config, robot } => {
            let config = PipelineConfig::load_layered(&config, robot.as_deref())?;
            refsense_transport::handle_shutdown_signals()?;
            Supervisor::new(config)?.run(refsense_transport::shutdown_requested)
        }
        Command::Status { config, robot } => {
            let config = PipelineConfig::load_layered(&config, robot.as_deref())?;
            for s in read_status(&config.supervisor.state_file)? {
                println!("{}", serde_json::to_string(&s)?);
            }
            Ok(())
        }
        Command::Check { config, robot } => {
            let config = PipelineConfig::load_layered(&config, robot.as_deref())?;
            for s in &config.services {
                let line = serde_json::json!({
                    "name": s.name,
                    "binary": s.binary,
                    "args": s.args,
                    "env": s.env,
                });
                println!("{line}");
            }
            Ok(())
        }
        Command::Clean => {
            let n = refsense_transport::cleanup_dead_nodes(&refsense_transport::config()?);
            println!("removed the resources of {n} dead iceoryx2 nodes");
            Ok(())
        }
        Command::Demo { bin_dir, league } => supervisor::demo::run_demo(bin_dir, league),
    }
}
