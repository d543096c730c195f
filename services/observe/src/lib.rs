//! `observe`: watches a running refsense pipeline from outside — live per-stage latency, rate,
//! losses and CPU time per message (`profile`, with a Chrome/Perfetto trace), and MCAP
//! recordings of any topics that replay into the same processes (`record`, `replay`).

pub mod format;
pub mod live;
pub mod ports;
pub mod procs;
pub mod profile;
pub mod record;
pub mod replay;
pub mod trace;
pub mod views;
