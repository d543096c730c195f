//! team-comms: args -> logging -> config -> run (or decode packet files).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use team_comms::Config;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "GameController (SPL 2025, HSL 2026) and team communication for one robot"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print each packet file (control, monitor, status or team message) as one JSON line.
    Decode {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Read control packets only in this league's layout (`spl-2025`, `hsl-2026`); by
        /// default each in the layout its version names.
        #[arg(long)]
        league: Option<refsense_spl::League>,
    },
    /// Run the service.
    Run {
        /// TOML configuration (see README.md); defaults for every missing key.
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        team: Option<u8>,
        #[arg(long)]
        player: Option<u8>,
        /// The league (`spl-2025`, `hsl-2026`), replacing the config file's `league` (and the
        /// defaults it brings).
        #[arg(long)]
        league: Option<refsense_spl::League>,
        /// Address to receive control packets on (default 0.0.0.0:3838).
        #[arg(long)]
        control_bind: Option<String>,
    },
}

fn main() -> ExitCode {
    refsense_cli::init_logging("team-comms");
    match Cli::parse().command {
        Command::Decode { files, league } => decode(&files, league),
        Command::Run {
            config,
            team,
            player,
            league,
            control_bind,
        } => {
            match load(config, team, player, league, control_bind).and_then(team_comms::run::run) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    tracing::error!("{e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

fn load(
    path: Option<PathBuf>,
    team: Option<u8>,
    player: Option<u8>,
    league: Option<refsense_spl::League>,
    control_bind: Option<String>,
) -> Result<Config> {
    let mut config = match &path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("failed to read config {}", p.display()))?;
            Config::from_toml_with(&text, league)
                .with_context(|| format!("failed to parse config {}", p.display()))?
        }
        None => Config::from_toml_with("", league).context("league defaults")?,
    };
    if let Some(t) = team {
        config.team_number = t;
    }
    if let Some(p) = player {
        config.player_number = p;
    }
    if let Some(c) = control_bind {
        config.network.control_bind = c;
    }
    // Checked here too, so an out-of-range value names the file it came from.
    if let Some(p) = &path {
        config
            .validate()
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("invalid config {}", p.display()))?;
    }
    Ok(config)
}

fn decode(files: &[PathBuf], league: Option<refsense_spl::League>) -> ExitCode {
    let mut failed = 0;
    for file in files {
        let result = std::fs::read(file)
            .map_err(|e| format!("cannot read: {e}"))
            .and_then(|bytes| team_comms::decode::decode_packet(&bytes, league));
        match result {
            Ok(mut json) => {
                json["file"] = serde_json::Value::String(file.display().to_string());
                println!("{json}");
            }
            Err(e) => {
                eprintln!("error: {}: {e}", file.display());
                failed += 1;
            }
        }
    }
    if failed > 0 {
        eprintln!(
            "error: {failed} of {} files could not be decoded",
            files.len()
        );
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
