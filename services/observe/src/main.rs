//! `observe`: profile, record and replay a running refsense pipeline.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};

use observe::ports::resolve_topics;
use observe::replay::Speed;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Watches a running refsense pipeline: latency profile, traces, MCAP record and replay, \
             Foxglove live view"
)]
struct Args {
    /// iceoryx2 prefix of the pipeline: a prefix (default: $REFSENSE_IOX_PREFIX or iox2_),
    /// `auto` (the one pipeline whose services run here) or `demo` (the newest
    /// `supervisor demo`, waited for up to 30 s).
    #[arg(long, global = true)]
    prefix: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Per topic and stage: rate, p50/p99/max wait and work, end to end since capture, losses;
    /// per process: CPU time per message. Refreshes every interval; the whole run at the end.
    Profile {
        /// Topics (full name or without `refsense/`), comma separated; default: all.
        #[arg(long, value_delimiter = ',')]
        topics: Option<Vec<String>>,
        /// One JSON object per interval (and one with "kind": "total" at the end).
        #[arg(long)]
        json: bool,
        /// Stop after this many seconds (default: SIGINT/SIGTERM, or the end of `--prefix demo`).
        #[arg(long)]
        duration: Option<f64>,
        /// Seconds between reports.
        #[arg(long, default_value_t = 1.0)]
        interval: f64,
        /// Write a Chrome trace / Perfetto JSON of the whole run to this file.
        #[arg(long)]
        trace: Option<PathBuf>,
    },
    /// Record topics into an MCAP file until SIGINT/SIGTERM or the end of `--duration`.
    Record {
        #[arg(short, long)]
        out: PathBuf,
        /// Topics, comma separated; default: all.
        #[arg(long, value_delimiter = ',')]
        topics: Option<Vec<String>>,
        #[arg(long)]
        duration: Option<f64>,
        /// Write uncompressed chunks (default: LZ4).
        #[arg(long)]
        no_compression: bool,
        /// Leave out the Foxglove view channels (`/foxglove/camera`, ...; docs/foxglove.md):
        /// only the raw channels `replay` reads. The camera view doubles a camera recording.
        #[arg(long)]
        no_views: bool,
    },
    /// Serve the Foxglove views of the running pipeline over the Foxglove WebSocket protocol
    /// (open `ws://HOST:PORT` in Foxglove). Does no work while nobody watches.
    Live {
        /// Port to listen on (0: any free port; the chosen one is printed).
        #[arg(long, default_value_t = 8765)]
        port: u16,
        /// Address to listen on; 0.0.0.0 for a laptop on the robot's network.
        #[arg(long, default_value = "127.0.0.1")]
        host: String,
        /// Topics whose views are served, comma separated; default: all with a view.
        #[arg(long, value_delimiter = ',')]
        topics: Option<Vec<String>>,
        /// Stop after this many seconds (default: SIGINT/SIGTERM).
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Publish a recording back into its topics.
    Replay {
        file: PathBuf,
        /// Topics to replay, comma separated; default: every refsense channel in the file.
        #[arg(long, value_delimiter = ',')]
        topics: Option<Vec<String>>,
        /// `realtime` (recorded pace), a factor (`2` = twice as fast) or `max` (as fast as the
        /// pipeline's processes keep up).
        #[arg(long, default_value = "realtime")]
        speed: Speed,
        /// Start again at the end, until SIGINT/SIGTERM.
        #[arg(long = "loop")]
        looped: bool,
        /// Keep the recorded CLOCK_MONOTONIC times (default: move them so the first message
        /// was captured now, as if it were live).
        #[arg(long)]
        original_times: bool,
    },
    /// One JSON object: channels, message counts, time span, and whether the file is complete.
    Info { file: PathBuf },
    /// One JSON line per message: header stamps and the payload's main fields.
    Dump {
        file: PathBuf,
        #[arg(long, value_delimiter = ',')]
        topics: Option<Vec<String>>,
    },
    /// One JSON line per running refsense service process: name, pid, iceoryx2 prefix.
    Ps,
}

fn main() -> ExitCode {
    refsense_cli::init_logging("observe");
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("observe: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn seconds(s: Option<f64>, what: &str) -> anyhow::Result<Option<Duration>> {
    s.map(|v| {
        Duration::try_from_secs_f64(v).map_err(|_| anyhow::anyhow!("{what}: {v} is not seconds"))
    })
    .transpose()
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut follow_pid = None;
    if let Some(spec) = &args.prefix {
        let (prefix, pid) = observe::procs::resolve_prefix(spec, Duration::from_secs(30))?;
        follow_pid = pid;
        // SAFETY: set before this process starts any thread or reads the variable elsewhere.
        unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, &prefix) };
    }
    let prefix = observe::procs::own_prefix();
    match args.command {
        Command::Profile {
            topics,
            json,
            duration,
            interval,
            trace,
        } => observe::profile::run(&observe::profile::ProfileOptions {
            prefix,
            follow_pid,
            topics: resolve_topics(topics.as_deref())?,
            json,
            duration: seconds(duration, "--duration")?,
            interval: seconds(Some(interval), "--interval")?
                .filter(|d| !d.is_zero())
                .ok_or_else(|| anyhow::anyhow!("--interval must be more than 0"))?,
            trace,
        }),
        Command::Record {
            out,
            topics,
            duration,
            no_compression,
            no_views,
        } => {
            let summary = observe::record::record(&observe::record::RecordOptions {
                out,
                topics: resolve_topics(topics.as_deref())?,
                duration: seconds(duration, "--duration")?,
                compress: !no_compression,
                views: !no_views,
            })?;
            println!("{}", serde_json::to_string(&summary)?);
            Ok(())
        }
        Command::Live {
            port,
            host,
            topics,
            duration,
        } => {
            let summary = observe::live::live(&observe::live::LiveOptions {
                host,
                port,
                topics: resolve_topics(topics.as_deref())?,
                duration: seconds(duration, "--duration")?,
            })?;
            println!("{}", serde_json::to_string(&summary)?);
            Ok(())
        }
        Command::Replay {
            file,
            topics,
            speed,
            looped,
            original_times,
        } => {
            let topics = match topics {
                Some(t) => Some(resolve_topics(Some(&t))?),
                None => None,
            };
            let summary = observe::replay::replay(&observe::replay::ReplayOptions {
                file,
                topics,
                speed,
                looped,
                original_times,
            })?;
            println!("{}", serde_json::to_string(&summary)?);
            Ok(())
        }
        Command::Info { file } => {
            println!("{}", observe::replay::info(&file)?);
            Ok(())
        }
        Command::Dump { file, topics } => {
            let topics = match topics {
                Some(t) => Some(resolve_topics(Some(&t))?),
                None => None,
            };
            let mut out = std::io::BufWriter::new(std::io::stdout().lock());
            let end = observe::replay::dump(&file, topics.as_deref(), &mut out)?;
            out.flush()?;
            if let Some(t) = end.truncated {
                eprintln!("observe dump: warning: {}: {t}", file.display());
            }
            Ok(())
        }
        Command::Ps => {
            for p in observe::procs::services() {
                println!(
                    "{}",
                    serde_json::json!({"name": p.name, "pid": p.pid, "parent": p.parent,
                        "prefix": p.prefix})
                );
            }
            Ok(())
        }
    }
}
