//! The demo's team: three team-comms robots of one team on loopback, and a GameController.
//!
//! Robot 1 is the pipeline's robot. Robot 2 is a teammate elsewhere on the field with its own
//! microphones and its own pipeline (capture, audio-feature, whistle-inference) on its own
//! iceoryx2 prefix, so what it reports to the team is its own detection. Robot 3 hears nothing.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;

use crate::config::{Restart, ServiceConfig};

use super::service;

const DEMO_TEAM: u8 = 24;

/// Three team-comms robots on loopback ports and a GameController emitter.
#[derive(Debug)]
pub struct TeamSim {
    configs: Vec<PathBuf>,
    control_ports: Vec<u16>,
    gc_socket: std::net::UdpSocket,
    /// iceoryx2 prefix of robot 2's own pipeline.
    robot2_prefix: String,
    /// What robot 2's microphones record.
    robot2_wav: PathBuf,
    league: refsense_spl::League,
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

impl TeamSim {
    /// Writes the robots' configs and robot 2's recording into `dir`; robot 2's pipeline runs
    /// on `robot2_prefix`.
    pub fn new(
        dir: &Path,
        robot2_prefix: String,
        league: refsense_spl::League,
    ) -> anyhow::Result<TeamSim> {
        let gc_socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let status_port = gc_socket.local_addr()?.port();
        let control_ports = (0..3)
            .map(|_| free_port())
            .collect::<anyhow::Result<Vec<_>>>()?;
        let team_ports = (0..3)
            .map(|_| free_port())
            .collect::<anyhow::Result<Vec<_>>>()?;
        let destinations: Vec<String> = team_ports
            .iter()
            .map(|p| format!("\"127.0.0.1:{p}\""))
            .collect();
        let mut configs = Vec::new();
        for i in 0..3 {
            // Robots 1 and 2 listen to their own pipeline (iceoryx2 in and out); 3 has none.
            let test = match i {
                2 => "[test]\nno_iceoryx = true\n",
                _ => "",
            };
            let text = format!(
                "league = \"{league}\"\nteam_number = {DEMO_TEAM}\nplayer_number = {}\n\
                 players_per_team = 3\n\
                 [network]\ncontrol_bind = \"127.0.0.1:{}\"\nstatus_port = {status_port}\n\
                 team_bind = \"127.0.0.1:{}\"\nteam_destinations = [{}]\n{test}",
                i + 1,
                control_ports[i],
                team_ports[i],
                destinations.join(", ")
            );
            let path = dir.join(format!("robot{}.toml", i + 1));
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            configs.push(path);
        }
        let (channels, _) = refsense_dsp::synth::demo_scene_heard_by(2);
        let robot2_wav = dir.join("demo-scene-robot2.wav");
        refsense_dsp::wav::write_i16(&robot2_wav, refsense_dsp::MODEL_SAMPLE_RATE_HZ, &channels)?;
        Ok(TeamSim {
            configs,
            control_ports,
            gc_socket,
            robot2_prefix,
            robot2_wav,
            league,
        })
    }

    /// The three team-comms processes and robot 2's feature and whistle stages.
    pub fn services(&self) -> Vec<ServiceConfig> {
        let mut services: Vec<ServiceConfig> = self
            .configs
            .iter()
            .enumerate()
            .map(|(i, config)| {
                let mut s = service(
                    &format!("team-comms-robot{}", i + 1),
                    vec![
                        "run".into(),
                        "--config".into(),
                        config.display().to_string(),
                    ],
                    Restart::Always,
                );
                s.binary = Some(PathBuf::from("team-comms"));
                s.env.insert("RUST_LOG".into(), "warn".into());
                s
            })
            .collect();
        for name in ["audio-feature", "whistle-inference"] {
            services.push(self.robot2(name, vec![], Restart::Always));
        }
        // Robot 2's team-comms hears robot 2's whistle-inference.
        services[1].env.insert(
            refsense_transport::PREFIX_ENV.into(),
            self.robot2_prefix.clone(),
        );
        services
    }

    /// Robot 2's capture: its own recording, started with robot 1's.
    pub fn capture(&self) -> ServiceConfig {
        self.robot2(
            "capture",
            vec![
                "--wav".into(),
                self.robot2_wav.display().to_string(),
                "--pace".into(),
                "realtime".into(),
            ],
            Restart::OnFailure,
        )
    }

    fn robot2(&self, binary: &str, args: Vec<String>, restart: Restart) -> ServiceConfig {
        let mut s = service(&format!("{binary}-robot2"), args, restart);
        s.binary = Some(PathBuf::from(binary));
        s.env.insert(
            refsense_transport::PREFIX_ENV.into(),
            self.robot2_prefix.clone(),
        );
        s
    }

    /// Sends SET (kick-off pending) at 2 Hz, like the GameController after the walk-in.
    pub fn start_game_controller(&self, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
        let socket = self
            .gc_socket
            .try_clone()
            .expect("clone of a bound UDP socket");
        let ports = self.control_ports.clone();
        let league = self.league;
        std::thread::spawn(move || {
            let mut packet = refsense_spl::ControlPacket::new_game_in(league, DEMO_TEAM, 5, 3);
            packet.state = refsense_spl::State::Set;
            let mut n = 0u8;
            while !stop.load(Ordering::Relaxed) {
                packet.packet_number = n;
                n = n.wrapping_add(1);
                let bytes = packet.encode().expect("the demo's packet encodes");
                for p in &ports {
                    let _ = socket.send_to(&bytes, ("127.0.0.1", *p));
                }
                std::thread::sleep(Duration::from_millis(500));
            }
        })
    }
}
