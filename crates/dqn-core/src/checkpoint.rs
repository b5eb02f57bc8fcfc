//! Checkpoints: safetensors weights plus a JSON sidecar, written atomically.
//!
//! [`DqnAgent::save`] with base path `B` (a trailing `.safetensors` or `.json` is stripped,
//! so `save("run/agent")` and `save("run/agent.safetensors")` are the same) writes three files:
//!
//! | file | content |
//! | --- | --- |
//! | `B.safetensors` | online network only, F32, names `net.0.weight`, `net.0.bias`, `net.2.weight`, … (PyTorch `nn.Sequential` layout; loads directly into [`plain_mlp::PlainMlp::from_safetensors_file`] or a PyTorch `nn.Sequential` via `load_state_dict`) |
//! | `B.train.safetensors` | training state: target network (`target.net.0.weight`, …) and optimiser moments (`optim.m`, `optim.v`, flat in parameter order) |
//! | `B.json` | [`CheckpointMeta`]: format version, config, network shape, step counters, ε, seed, RNG positions |
//!
//! Each file is written to a temporary file in the same directory, flushed, and renamed over
//! the destination, so a crash never leaves a half-written file under the final name. The
//! sidecar is written last.
//!
//! [`DqnAgent::load`] restores everything except the replay buffer (which is not saved; a
//! resumed agent refills it before training again). After `save` + `load`, weights, target
//! weights, optimiser state, counters, ε and RNG positions are bit-equal, so training continues
//! exactly as it would have (given the same replay content).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use crate::agent::{STREAM_EXPLORE, STREAM_REPLAY, seeded};
use crate::network::TensorMap;
use crate::{DqnAgent, DqnConfig, DqnError};

/// Format tag written into every sidecar.
pub const CHECKPOINT_FORMAT: &str = "dqn-core/1";

/// The JSON sidecar of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Always [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// The agent's configuration.
    pub config: DqnConfig,
    /// Observation length.
    pub obs_dim: usize,
    /// Number of actions.
    pub n_actions: usize,
    /// Layer sizes `[obs_dim, hidden.., n_actions]`.
    pub shape: Vec<usize>,
    /// Names of the tensors in the weights file, in layer order.
    pub tensor_names: Vec<String>,
    /// Observed steps.
    pub num_steps: u64,
    /// Gradient steps.
    pub num_updates: u64,
    /// Target updates.
    pub num_target_updates: u64,
    /// Exploration ticks.
    pub exploration_ticks: u64,
    /// ε at save time (informational; recomputed from the schedule on load).
    pub epsilon: f64,
    /// Seed (same as `config.seed`).
    pub seed: u64,
    /// Optimiser step counter (Adam bias correction).
    pub optimizer_step: u64,
    /// Word position of the exploration RNG (decimal u128).
    pub rng_explore_word_pos: String,
    /// Word position of the replay-sampling RNG (decimal u128).
    pub rng_replay_word_pos: String,
}

/// The three file names of checkpoint base `path`: `(weights, train_state, sidecar)`.
pub fn checkpoint_paths(path: impl AsRef<Path>) -> (PathBuf, PathBuf, PathBuf) {
    let p = path.as_ref();
    let base = match p.extension().and_then(|e| e.to_str()) {
        Some("safetensors") | Some("json") => p.with_extension(""),
        _ => p.to_path_buf(),
    };
    let with = |suffix: &str| {
        let mut s = base.as_os_str().to_os_string();
        s.push(suffix);
        PathBuf::from(s)
    };
    (
        with(".safetensors"),
        with(".train.safetensors"),
        with(".json"),
    )
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DqnError + '_ {
    move |source| DqnError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DqnError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let unique = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.tmp-{}-{unique}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io_err(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn serialize(tensors: &[(String, Vec<usize>, Vec<u8>)]) -> Result<Vec<u8>, DqnError> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, b)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| DqnError::ShapeMismatch(e.to_string()))
        })
        .collect::<Result<_, _>>()?;
    let meta = HashMap::from([("format".to_string(), CHECKPOINT_FORMAT.to_string())]);
    safetensors::serialize(views, Some(meta)).map_err(|e| DqnError::BadCheckpoint {
        path: PathBuf::new(),
        reason: e.to_string(),
    })
}

/// Reads every tensor of a safetensors file as `name → (shape, f32 values)`.
/// Only F32 tensors are accepted.
fn read_f32_tensors(path: &Path) -> Result<TensorMap, DqnError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    parse_f32_tensors(&bytes, path)
}

fn parse_f32_tensors(bytes: &[u8], path: &Path) -> Result<TensorMap, DqnError> {
    let bad = |reason: String| DqnError::BadCheckpoint {
        path: path.to_path_buf(),
        reason,
    };
    let st = SafeTensors::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(bad(format!(
                "tensor `{name}` is {:?}, only F32 is supported",
                view.dtype()
            )));
        }
        let vals: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.insert(name, (view.shape().to_vec(), vals));
    }
    Ok(out)
}

fn strip_prefix(map: &TensorMap, prefix: &str) -> TensorMap {
    map.iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix).map(|s| (s.to_string(), v.clone())))
        .collect()
}

impl DqnAgent {
    /// Saves a checkpoint under base path `path` (see the [`checkpoint`](crate::checkpoint)
    /// module for the three files and their names). Existing files are replaced atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), DqnError> {
        let (weights_path, train_path, meta_path) = checkpoint_paths(path);
        let online = self.online.named_tensors()?;
        let target = self.target.named_tensors()?;
        let weights: Vec<_> = online
            .iter()
            .map(|(n, s, v)| (n.clone(), s.clone(), f32_bytes(v)))
            .collect();
        let mut train: Vec<_> = target
            .iter()
            .map(|(n, s, v)| (format!("target.{n}"), s.clone(), f32_bytes(v)))
            .collect();
        let (m, v) = self.optim.state()?;
        if !m.is_empty() {
            train.push(("optim.m".into(), vec![m.len()], f32_bytes(&m)));
        }
        train.push(("optim.v".into(), vec![v.len()], f32_bytes(&v)));
        let meta = CheckpointMeta {
            format: CHECKPOINT_FORMAT.into(),
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            n_actions: self.n_actions,
            shape: self.online.shape().to_vec(),
            tensor_names: self.online.names().to_vec(),
            num_steps: self.num_steps,
            num_updates: self.num_updates,
            num_target_updates: self.num_target_updates,
            exploration_ticks: self.exploration_ticks,
            epsilon: self.epsilon,
            seed: self.config.seed,
            optimizer_step: self.optim.step,
            rng_explore_word_pos: self.rng.get_word_pos().to_string(),
            rng_replay_word_pos: self.replay_rng.get_word_pos().to_string(),
        };
        let json = serde_json::to_vec_pretty(&meta).map_err(|source| DqnError::Json {
            path: meta_path.clone(),
            source,
        })?;
        write_atomic(&weights_path, &serialize(&weights)?)?;
        write_atomic(&train_path, &serialize(&train)?)?;
        write_atomic(&meta_path, &json)
    }

    /// Loads a checkpoint written by [`save`](Self::save) (same base-path rules).
    ///
    /// The agent is rebuilt from the sidecar's config and shape, then its state is restored. A
    /// missing `B.train.safetensors` is tolerated: the target network is then a copy of the
    /// online one and the optimiser starts fresh. Weights whose shapes differ from the
    /// sidecar's shape give [`DqnError::ShapeMismatch`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, DqnError> {
        let (weights_path, train_path, meta_path) = checkpoint_paths(path);
        let json = std::fs::read(&meta_path).map_err(io_err(&meta_path))?;
        let meta: CheckpointMeta =
            serde_json::from_slice(&json).map_err(|source| DqnError::Json {
                path: meta_path.clone(),
                source,
            })?;
        let bad = |reason: String| DqnError::BadCheckpoint {
            path: meta_path.clone(),
            reason,
        };
        if meta.format != CHECKPOINT_FORMAT {
            return Err(bad(format!(
                "format `{}`, expected `{CHECKPOINT_FORMAT}`",
                meta.format
            )));
        }
        let mut agent = DqnAgent::new(meta.obs_dim, meta.n_actions, meta.config.clone())?;
        if agent.online.shape() != meta.shape.as_slice() {
            return Err(DqnError::ShapeMismatch(format!(
                "sidecar shape {:?} does not match config (gives {:?})",
                meta.shape,
                agent.online.shape()
            )));
        }
        let weights = read_f32_tensors(&weights_path)?;
        agent.online.load_named(&weights)?;
        if train_path.exists() {
            let train = read_f32_tensors(&train_path)?;
            let target = strip_prefix(&train, "target.");
            agent.target.load_named(&target)?;
            let empty = (Vec::new(), Vec::new());
            let m = train.get("optim.m").unwrap_or(&empty);
            let v = train
                .get("optim.v")
                .ok_or_else(|| bad(format!("{} lacks `optim.v`", train_path.display())))?;
            agent.optim.set_state(&m.1, &v.1, meta.optimizer_step)?;
        } else {
            agent.target.copy_from(&agent.online)?;
        }
        let pos = |s: &str| {
            s.parse::<u128>()
                .map_err(|e| bad(format!("bad RNG position `{s}`: {e}")))
        };
        agent.rng = seeded(meta.seed, STREAM_EXPLORE);
        agent.rng.set_word_pos(pos(&meta.rng_explore_word_pos)?);
        agent.replay_rng = seeded(meta.seed, STREAM_REPLAY);
        agent
            .replay_rng
            .set_word_pos(pos(&meta.rng_replay_word_pos)?);
        agent.num_steps = meta.num_steps;
        agent.num_updates = meta.num_updates;
        agent.num_target_updates = meta.num_target_updates;
        agent.exploration_ticks = meta.exploration_ticks;
        agent.epsilon = agent.config.exploration.epsilon_at(meta.exploration_ticks);
        Ok(agent)
    }

    /// Loads network weights only from a safetensors file (F32) — e.g. `B.safetensors` of a
    /// checkpoint or a PyTorch state dict saved with `safetensors.torch.save_file` — into both
    /// the online and the target network. Optimiser state and counters are untouched.
    ///
    /// Tensors named like ours (`net.0.weight`, `net.0.bias`, `net.2.weight`, …) load
    /// directly. Any other Linear-stack naming (`<prefix>.weight` / `<prefix>.bias`, e.g.
    /// `fc1`, `fc2`, `fc3`) is accepted too, layers ordered by a natural sort of the prefixes
    /// (as [`plain_mlp::PlainMlp::from_safetensors_bytes`] does).
    ///
    /// Fails with [`DqnError::ShapeMismatch`] (agent unchanged) when the layer shapes differ
    /// from this agent's network, or tensors are missing or extra.
    pub fn load_weights(&mut self, path: impl AsRef<Path>) -> Result<(), DqnError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(io_err(path))?;
        self.load_weights_impl(&bytes, path)
    }

    /// [`load_weights`](Self::load_weights) from in-memory safetensors bytes.
    pub fn load_weights_from_bytes(&mut self, bytes: &[u8]) -> Result<(), DqnError> {
        self.load_weights_impl(bytes, Path::new("<bytes>"))
    }

    fn load_weights_impl(&mut self, bytes: &[u8], path: &Path) -> Result<(), DqnError> {
        let weights = parse_f32_tensors(bytes, path)?;
        let weights = if weights.keys().any(|k| k.starts_with("net.")) {
            weights
        } else {
            // Another naming scheme: let plain-mlp group and order the layers.
            let mlp = plain_mlp::PlainMlp::from_safetensors_bytes(bytes).map_err(|e| {
                DqnError::ShapeMismatch(format!("{}: not a Linear stack: {e}", path.display()))
            })?;
            if mlp.shape() != self.online.shape() {
                return Err(DqnError::ShapeMismatch(format!(
                    "{}: layer sizes {:?}, the network needs {:?}",
                    path.display(),
                    mlp.shape(),
                    self.online.shape()
                )));
            }
            let mut renamed = TensorMap::new();
            for (l, layer) in mlp.layers().iter().enumerate() {
                let prefix = crate::network::layer_prefix(l);
                renamed.insert(
                    format!("{prefix}.weight"),
                    (vec![layer.out_dim, layer.in_dim], layer.weight.clone()),
                );
                renamed.insert(
                    format!("{prefix}.bias"),
                    (vec![layer.out_dim], layer.bias.clone()),
                );
            }
            renamed
        };
        self.online.load_named(&weights)?;
        self.target.copy_from(&self.online)
    }

    /// The online network as safetensors bytes (the content of `B.safetensors`).
    pub fn weights_to_safetensors_bytes(&self) -> Result<Vec<u8>, DqnError> {
        let online = self.online.named_tensors()?;
        let weights: Vec<_> = online
            .iter()
            .map(|(n, s, v)| (n.clone(), s.clone(), f32_bytes(v)))
            .collect();
        serialize(&weights)
    }
}
