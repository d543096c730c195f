//! `models/whistle/MANIFEST.toml`: per-model threshold, debounce and cost, written by the
//! training side (`make_manifest.py`). Only the fields the service uses are read.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
pub struct Manifest {
    #[serde(default)]
    pub shipped: Option<String>,
    #[serde(default)]
    pub models: BTreeMap<String, ModelEntry>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ModelEntry {
    pub file: String,
    #[serde(default)]
    pub threshold: Option<f32>,
    #[serde(default)]
    pub debounce_frames: Option<u32>,
    #[serde(default)]
    pub macs_per_frame: Option<u64>,
    #[serde(default)]
    pub params: Option<u64>,
    #[serde(default)]
    pub reference_vectors: Option<String>,
    #[serde(default)]
    pub sha256: Option<String>,
}

impl Manifest {
    pub fn read(path: &Path) -> anyhow::Result<Manifest> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("{}: not a valid manifest", path.display()))
    }

    /// The manifest beside `model` (same directory), if there is one.
    pub fn beside(model: &Path) -> Option<PathBuf> {
        let p = model.parent()?.join("MANIFEST.toml");
        p.is_file().then_some(p)
    }

    /// The entry whose `file` is the model's file name.
    pub fn entry_for(&self, model: &Path) -> Option<(&str, &ModelEntry)> {
        let file = model.file_name()?.to_str()?;
        self.models
            .iter()
            .find(|(_, e)| Path::new(&e.file).file_name().and_then(|f| f.to_str()) == Some(file))
            .map(|(k, e)| (k.as_str(), e))
    }
}
