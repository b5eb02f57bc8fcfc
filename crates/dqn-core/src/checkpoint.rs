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
//! | `B.replay.safetensors` | only from [`DqnAgent::save_full`]: the whole replay buffer ([`ReplayBuffer::to_safetensors_bytes`]) |
//!
//! Each file is written to a temporary file in the same directory, flushed, and renamed over
//! the destination, so a crash never leaves a half-written file under the final name. The
//! sidecar is written last.
//!
//! [`DqnAgent::load`] restores everything except the replay buffer (which `save` does not
//! write; a resumed agent refills it before training again). After `save` + `load`, weights,
//! target weights, optimiser state, counters, ε and RNG positions are bit-equal, so training
//! continues exactly as it would have given the same replay content. [`DqnAgent::save_full`]
//! and [`DqnAgent::load_full`] also carry the buffer, so training continues exactly, full stop
//! (tested in `tests/full_checkpoint.rs`: the resumed agent's weights equal the
//! uninterrupted agent's bit for bit).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use crate::agent::{STREAM_EXPLORE, STREAM_REPLAY, seeded};
use crate::network::TensorMap;
use crate::{DqnAgent, DqnConfig, DqnError, ReplayBuffer};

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
    /// Set by [`DqnAgent::save_full`]: the replay buffer's
    /// [`total_pushed`](crate::ReplayBuffer::total_pushed) at save time, which
    /// [`DqnAgent::load_full`] checks against `B.replay.safetensors` (a buffer file from
    /// another save is refused). Absent in weights-and-state checkpoints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replay_total_pushed: Option<u64>,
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

/// The replay-buffer file of checkpoint base `path` (written by [`DqnAgent::save_full`]):
/// `B.replay.safetensors`.
pub fn replay_path(path: impl AsRef<Path>) -> PathBuf {
    let (weights, _, _) = checkpoint_paths(path);
    weights.with_extension("replay.safetensors")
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
        self.save_impl(path.as_ref(), None)
    }

    /// [`save`](Self::save) plus the whole replay buffer, bit for bit, as
    /// `B.replay.safetensors` ([`replay_path`]): everything [`load_full`](Self::load_full)
    /// needs to continue training exactly as this agent would have (same weights, target,
    /// optimiser moments, counters, ε position, both RNG streams, and buffer).
    ///
    /// Each of the four files is replaced atomically, the sidecar last, but not the four
    /// together: a process killed in the middle of a save over an older checkpoint can leave
    /// a mixed set, which `load_full` detects (the sidecar records the buffer's
    /// `total_pushed`) and refuses. Trainers that must survive a kill at any point save each
    /// checkpoint under a fresh base path and then point to it (as `shepherd-rl`'s trainers
    /// do).
    ///
    /// ```
    /// use dqn_core::{DqnAgent, DqnConfig, Transition};
    /// let cfg = DqnConfig { batch_size: 2, learning_starts: 2, hidden_sizes: vec![4],
    ///     ..DqnConfig::default() };
    /// let mut agent = DqnAgent::new(1, 2, cfg).unwrap();
    /// for i in 0..5 {
    ///     let a = agent.act(&[i as f32]).unwrap();
    ///     agent.observe(Transition { obs: vec![i as f32], action: a, reward: 1.0,
    ///         next_obs: vec![0.0], terminated: true, truncated: false }).unwrap();
    /// }
    /// let dir = std::env::temp_dir().join(format!("dqn-full-doc-{}", std::process::id()));
    /// std::fs::create_dir_all(&dir).unwrap();
    /// agent.save_full(dir.join("agent")).unwrap();
    /// let back = DqnAgent::load_full(dir.join("agent")).unwrap();
    /// assert_eq!(back.buffer(), agent.buffer());
    /// assert_eq!(back.online_parameters().unwrap(), agent.online_parameters().unwrap());
    /// # std::fs::remove_dir_all(&dir).unwrap();
    /// ```
    pub fn save_full(&self, path: impl AsRef<Path>) -> Result<(), DqnError> {
        let path = path.as_ref();
        let replay = replay_path(path);
        write_atomic(&replay, &self.buffer.to_safetensors_bytes()?)?;
        self.save_impl(path, Some(self.buffer.total_pushed()))
    }

    /// Loads a checkpoint written by [`save_full`](Self::save_full): [`load`](Self::load)
    /// plus the replay buffer. Fails with [`DqnError::BadCheckpoint`] when the sidecar was
    /// written by [`save`](Self::save) (no buffer recorded), or the buffer file is missing,
    /// malformed, of another capacity or observation length, or from another save.
    pub fn load_full(path: impl AsRef<Path>) -> Result<Self, DqnError> {
        let path = path.as_ref();
        let (_, _, meta_path) = checkpoint_paths(path);
        let replay = replay_path(path);
        let (mut agent, meta) = Self::load_impl(path, true)?;
        let bad = |reason: String| DqnError::BadCheckpoint {
            path: replay.clone(),
            reason,
        };
        let bytes = std::fs::read(&replay).map_err(io_err(&replay))?;
        let buffer =
            ReplayBuffer::from_safetensors_bytes(&bytes).map_err(|e| bad(format!("{e}")))?;
        if meta.replay_total_pushed != Some(buffer.total_pushed()) {
            return Err(bad(format!(
                "holds {} pushed transitions, the sidecar {} records {:?}: not from the same save",
                buffer.total_pushed(),
                meta_path.display(),
                meta.replay_total_pushed
            )));
        }
        if buffer.capacity() != agent.config.buffer_size || buffer.obs_dim() != agent.obs_dim {
            return Err(bad(format!(
                "capacity {} / obs_dim {}, the agent has buffer_size {} / obs_dim {}",
                buffer.capacity(),
                buffer.obs_dim(),
                agent.config.buffer_size,
                agent.obs_dim
            )));
        }
        if let Some(a) = buffer.max_action().filter(|&a| a >= agent.n_actions) {
            return Err(bad(format!(
                "holds action {a}, the agent has {} actions",
                agent.n_actions
            )));
        }
        agent.buffer = buffer;
        Ok(agent)
    }

    fn save_impl(&self, path: &Path, replay_total_pushed: Option<u64>) -> Result<(), DqnError> {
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
            replay_total_pushed,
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
        Ok(Self::load_impl(path.as_ref(), false)?.0)
    }

    /// The agent and the sidecar it was rebuilt from.
    fn load_impl(path: &Path, full: bool) -> Result<(Self, CheckpointMeta), DqnError> {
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
        if full && meta.replay_total_pushed.is_none() {
            return Err(bad(
                "written by `save`, not `save_full`: it holds no replay buffer".into(),
            ));
        }
        if full && !train_path.exists() {
            return Err(bad(format!("{} is missing", train_path.display())));
        }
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
        Ok((agent, meta))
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
