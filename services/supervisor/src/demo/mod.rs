//! `supervisor demo`: the whole pipeline on embedded input (a generated 4-microphone scene), no
//! robot and no external files needed. Starts the real service processes under a real
//! supervisor on an isolated iceoryx2 prefix, prints what each stage produced and the
//! per-stage latency, and ends by itself.
//!
//! [`DemoPlan`] writes the input and lists the services, [`TeamSim`] is the team around the
//! pipeline's robot, [`DemoMonitor`] prints what the pipeline publishes.

mod monitor;
mod plan;
mod team;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use refsense_transport::{Transport, Waiter};

pub use monitor::{DemoMonitor, MonitorPorts};
pub use plan::DemoPlan;
use plan::service;
pub use team::TeamSim;

use crate::supervise::Supervisor;

pub fn run_demo(bin_dir: Option<PathBuf>, league: refsense_spl::League) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("refsense-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // An isolated iceoryx2 prefix: the demo never touches a pipeline already running here.
    let prefix = format!("rsdemo{}_", std::process::id());
    // SAFETY: set before any thread is started; children inherit it.
    unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, &prefix) };
    let plan = DemoPlan::new(
        dir,
        bin_dir,
        format!("rsdemo{}r2_", std::process::id()),
        league,
    )?;

    let transport = Transport::new("demo-monitor")?;
    let ports = MonitorPorts::new(&transport)?;
    let mut monitor = DemoMonitor::new(&transport)?;
    let gc_stop = Arc::new(AtomicBool::new(false));
    let gc_thread = plan
        .team
        .as_ref()
        .map(|t| t.start_game_controller(Arc::clone(&gc_stop)));
    if plan.team.is_some() {
        println!(
            "team: 3 team-comms robots of team 24 on loopback ({league}), a GameController sending SET at 2 Hz (v{} packets{});",
            league.control_version(),
            if league.has_standby() {
                ""
            } else {
                ": robots see SET for 10 s after the kick-off whistle"
            }
        );
        println!(
            "      robot 1 hears the pipeline's whistles, robot 2 its own microphones (its own pipeline), robot 3 hears nothing"
        );
    }

    let stop = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let sup_thread = supervise(&plan, Arc::clone(&stop), Arc::clone(&done))?;
    let mut finished_at: Option<Instant> = None;
    let started = Instant::now();
    Waiter::new()?.run(
        &ports.sources(),
        Some(Duration::from_millis(100)),
        || -> anyhow::Result<_> {
            monitor.step(&ports)?;
            if done.load(Ordering::Relaxed) {
                // Let the last frames drain through the pipeline.
                let at = *finished_at.get_or_insert_with(Instant::now);
                if at.elapsed() > Duration::from_millis(800) {
                    return Ok(core::ops::ControlFlow::Break(()));
                }
            }
            if started.elapsed() > Duration::from_secs(60) {
                anyhow::bail!("demo did not finish within 60 s");
            }
            Ok(core::ops::ControlFlow::Continue(()))
        },
    )?;
    stop.store(true, Ordering::Relaxed);
    gc_stop.store(true, Ordering::Relaxed);
    if let Some(g) = gc_thread {
        let _ = g.join();
    }
    sup_thread
        .join()
        .map_err(|_| anyhow::anyhow!("supervisor thread panicked"))??;

    monitor.print_summary(&ports, plan.whistle, plan.pose, plan.team.is_some());
    let _ = std::fs::remove_dir_all(&plan.dir);
    Ok(())
}

/// Runs the plan's services under a [`Supervisor`] on its own thread until `stop`; sets `done`
/// once the pipeline robot's capture (the only service that ends) has exited: the input is over.
fn supervise(
    plan: &DemoPlan,
    stop: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
) -> anyhow::Result<std::thread::JoinHandle<anyhow::Result<()>>> {
    let mut sup = Supervisor::new(plan.pipeline.clone())?;
    Ok(std::thread::spawn(move || -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            sup.step();
            if sup
                .status()
                .iter()
                .any(|s| s.name == "capture" && s.state == "exited")
            {
                done.store(true, Ordering::Relaxed);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        sup.stop_all();
        Ok(())
    }))
}
