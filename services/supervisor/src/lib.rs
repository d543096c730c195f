//! The supervisor's parts as a library, so tests drive them without the binary.

pub mod config;
pub mod demo;
pub mod supervise;
