//! Fixed-capacity ring replay buffer with uniform sampling.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::DqnError;

/// One environment step `(s, a, r, s', terminated, truncated)`.
///
/// `terminated` means the MDP reached a terminal state: the TD target is `r` alone.
/// `truncated` means the episode was cut short (time limit) in a non-terminal state: the target
/// still bootstraps through `s'`. The buffer stores both flags separately; only `terminated`
/// stops bootstrapping.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Observation `s`.
    pub obs: Vec<f32>,
    /// Action taken in `s`.
    pub action: usize,
    /// Reward received.
    pub reward: f32,
    /// Next observation `s'` (for a terminal step: whatever the environment returned).
    pub next_obs: Vec<f32>,
    /// `s'` is terminal (no bootstrap).
    pub terminated: bool,
    /// The episode was cut after this step without reaching a terminal state (bootstrap).
    pub truncated: bool,
}

/// A sampled minibatch, laid out for the tensor boundary (row-major `[batch][obs_dim]`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// Number of transitions in the batch.
    pub batch_size: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Buffer slots the rows came from (physical slot indices, see
    /// [`ReplayBuffer::get_slot`]).
    pub indices: Vec<usize>,
    /// `[batch][obs_dim]` observations.
    pub obs: Vec<f32>,
    /// `[batch]` actions (i64 for `gather`).
    pub actions: Vec<i64>,
    /// `[batch]` rewards.
    pub rewards: Vec<f32>,
    /// `[batch][obs_dim]` next observations.
    pub next_obs: Vec<f32>,
    /// `[batch]` 1.0 where terminated, else 0.0.
    pub terminated: Vec<f32>,
    /// `[batch]` truncation flags (informational; truncation bootstraps).
    pub truncated: Vec<bool>,
}

/// Rewrites the `__metadata__` object at the start of a safetensors header with its keys
/// sorted, so that the same buffer always gives the same bytes: safetensors takes the metadata
/// as a `HashMap`, whose order changes from one process to the next. The object keeps its
/// length (the same keys and values, compact JSON), so no offset changes; anything unexpected
/// leaves the bytes as they are.
fn sort_header_metadata(bytes: &mut [u8]) {
    const PREFIX: &[u8] = b"{\"__metadata__\":";
    let Some(n) = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .and_then(|b| usize::try_from(u64::from_le_bytes(b)).ok())
    else {
        return;
    };
    let Some(header) = bytes.get_mut(8..8usize.saturating_add(n)) else {
        return;
    };
    if !header.starts_with(PREFIX) {
        return;
    }
    let start = PREFIX.len();
    // Our keys and values hold no braces, so the object ends at the first `}`.
    let Some(len) = header[start..]
        .iter()
        .position(|&b| b == b'}')
        .map(|i| i + 1)
    else {
        return;
    };
    let object = &header[start..start + len];
    let Ok(map) = serde_json::from_slice::<std::collections::BTreeMap<String, String>>(object)
    else {
        return;
    };
    let Ok(sorted) = serde_json::to_vec(&map) else {
        return;
    };
    if sorted.len() == len {
        header[start..start + len].copy_from_slice(&sorted);
    }
}

/// Fixed-capacity ring buffer of transitions.
///
/// Memory grows with the number of stored transitions up to `capacity`, after which the
/// oldest transition is overwritten. Any number of agents may push into one buffer (parameter
/// sharing); the buffer does not care who produced a transition.
///
/// ```
/// use dqn_core::{ReplayBuffer, Transition};
/// use rand::SeedableRng;
/// let mut buf = ReplayBuffer::new(2, 1).unwrap();
/// for i in 0..3 {
///     buf.push(Transition { obs: vec![i as f32], action: 0, reward: 0.0,
///         next_obs: vec![0.0], terminated: false, truncated: false }).unwrap();
/// }
/// assert_eq!(buf.len(), 2);
/// assert_eq!(buf.get(0).unwrap().obs, vec![1.0]); // oldest surviving
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let b = buf.sample(4, &mut rng).unwrap(); // with replacement
/// assert!(b.obs.iter().all(|&o| o == 1.0 || o == 2.0));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<usize>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    /// Next slot to write once full.
    pos: usize,
    total_pushed: u64,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` transitions with observations of length `obs_dim`.
    pub fn new(capacity: usize, obs_dim: usize) -> Result<Self, DqnError> {
        if capacity == 0 {
            return Err(DqnError::config("buffer_size", "must be at least 1"));
        }
        if obs_dim == 0 {
            return Err(DqnError::config("obs_dim", "must be at least 1"));
        }
        Ok(ReplayBuffer {
            capacity,
            obs_dim,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            pos: 0,
            total_pushed: 0,
        })
    }

    /// Maximum number of transitions held.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Number of transitions held (≤ capacity).
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Transitions pushed since creation (or the last [`clear`](Self::clear)), overwritten ones
    /// included.
    pub fn total_pushed(&self) -> u64 {
        self.total_pushed
    }

    /// The largest action stored (`None` when empty).
    pub fn max_action(&self) -> Option<usize> {
        self.actions.iter().copied().max()
    }

    /// Removes everything (keeps the allocation).
    pub fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.pos = 0;
        self.total_pushed = 0;
    }

    /// Stores a transition, overwriting the oldest when full.
    ///
    /// Fails (storing nothing) when an observation has the wrong length or an observation or
    /// the reward is not finite. The action is not range-checked here (the buffer does not
    /// know the number of actions); [`DqnAgent::push`](crate::DqnAgent::push) checks it.
    pub fn push(&mut self, t: Transition) -> Result<(), DqnError> {
        self.push_slices(
            &t.obs,
            t.action,
            t.reward,
            &t.next_obs,
            t.terminated,
            t.truncated,
        )
    }

    /// [`push`](Self::push) without building a [`Transition`].
    pub fn push_slices(
        &mut self,
        obs: &[f32],
        action: usize,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<(), DqnError> {
        let d = self.obs_dim;
        for (what, o) in [("obs", obs), ("next_obs", next_obs)] {
            if o.len() != d {
                return Err(DqnError::ObsDim {
                    expected: d,
                    got: o.len(),
                });
            }
            if !o.iter().all(|v| v.is_finite()) {
                return Err(DqnError::NonFinite { what });
            }
        }
        if !reward.is_finite() {
            return Err(DqnError::NonFinite { what: "reward" });
        }
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.next_obs.extend_from_slice(next_obs);
            self.actions.push(action);
            self.rewards.push(reward);
            self.terminated.push(terminated);
            self.truncated.push(truncated);
            self.pos = self.len() % self.capacity;
        } else {
            let i = self.pos;
            self.obs[i * d..(i + 1) * d].copy_from_slice(obs);
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(next_obs);
            self.actions[i] = action;
            self.rewards[i] = reward;
            self.terminated[i] = terminated;
            self.truncated[i] = truncated;
            self.pos = (i + 1) % self.capacity;
        }
        self.total_pushed += 1;
        Ok(())
    }

    /// The transition in physical slot `slot` (as in [`Batch::indices`]), if filled.
    pub fn get_slot(&self, slot: usize) -> Option<Transition> {
        if slot >= self.len() {
            return None;
        }
        let d = self.obs_dim;
        Some(Transition {
            obs: self.obs[slot * d..(slot + 1) * d].to_vec(),
            action: self.actions[slot],
            reward: self.rewards[slot],
            next_obs: self.next_obs[slot * d..(slot + 1) * d].to_vec(),
            terminated: self.terminated[slot],
            truncated: self.truncated[slot],
        })
    }

    /// The `i`-th stored transition in age order (`0` = oldest still held).
    pub fn get(&self, i: usize) -> Option<Transition> {
        if i >= self.len() {
            return None;
        }
        let slot = if self.len() < self.capacity {
            i
        } else {
            (self.pos + i) % self.capacity
        };
        self.get_slot(slot)
    }

    /// Samples `batch_size` transitions uniformly **with replacement** (as Stable-Baselines3
    /// does) into a new [`Batch`].
    pub fn sample(&self, batch_size: usize, rng: &mut ChaCha8Rng) -> Result<Batch, DqnError> {
        let mut b = Batch::default();
        self.sample_into(batch_size, rng, &mut b)?;
        Ok(b)
    }

    /// Like [`sample`](Self::sample) but reuses `out`'s allocations.
    ///
    /// Fails with [`DqnError::NotEnoughSamples`] when the buffer is empty or `batch_size` is 0.
    pub fn sample_into(
        &self,
        batch_size: usize,
        rng: &mut ChaCha8Rng,
        out: &mut Batch,
    ) -> Result<(), DqnError> {
        let n = self.len();
        if n == 0 || batch_size == 0 {
            return Err(DqnError::NotEnoughSamples {
                requested: batch_size,
                len: n,
            });
        }
        self.gather_into((0..batch_size).map(|_| rng.random_range(0..n)), out);
        Ok(())
    }
}

impl ReplayBuffer {
    /// Like [`sample_into`](Self::sample_into) but **without replacement**: `batch_size`
    /// distinct slots, uniformly (Python's `random.sample`, as the paper authors' agent
    /// draws). Fails with [`DqnError::NotEnoughSamples`] when fewer than `batch_size`
    /// transitions are stored or `batch_size` is 0.
    pub fn sample_distinct_into(
        &self,
        batch_size: usize,
        rng: &mut ChaCha8Rng,
        out: &mut Batch,
    ) -> Result<(), DqnError> {
        let n = self.len();
        if batch_size == 0 || n < batch_size {
            return Err(DqnError::NotEnoughSamples {
                requested: batch_size,
                len: n,
            });
        }
        let picks = rand::seq::index::sample(rng, n, batch_size);
        self.gather_into(picks.iter(), out);
        Ok(())
    }

    fn gather_into(&self, slots: impl Iterator<Item = usize>, out: &mut Batch) {
        let d = self.obs_dim;
        out.obs_dim = d;
        out.indices.clear();
        out.obs.clear();
        out.actions.clear();
        out.rewards.clear();
        out.next_obs.clear();
        out.terminated.clear();
        out.truncated.clear();
        for i in slots {
            out.indices.push(i);
            out.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            out.actions.push(self.actions[i] as i64);
            out.rewards.push(self.rewards[i]);
            out.terminated
                .push(if self.terminated[i] { 1.0 } else { 0.0 });
            out.truncated.push(self.truncated[i]);
        }
        out.batch_size = out.indices.len();
    }
}

/// Format tag in the metadata of a serialised buffer.
pub const REPLAY_FORMAT: &str = "dqn-core-replay/1";

impl ReplayBuffer {
    /// The whole buffer, bit for bit, as safetensors bytes: tensors `obs` and `next_obs`
    /// (F32 `[len, obs_dim]`, physical slot order), `actions` (I64), `rewards` (F32),
    /// `terminated` and `truncated` (U8), and metadata `capacity`, `obs_dim`, `pos`,
    /// `total_pushed`. [`from_safetensors_bytes`](Self::from_safetensors_bytes) restores an
    /// equal buffer (same slots, same write position), so sampling continues exactly.
    ///
    /// ```
    /// use dqn_core::{ReplayBuffer, Transition};
    /// let mut buf = ReplayBuffer::new(2, 1).unwrap();
    /// for i in 0..3 {
    ///     buf.push(Transition { obs: vec![i as f32], action: i, reward: -1.5, next_obs: vec![0.5],
    ///         terminated: i == 2, truncated: false }).unwrap();
    /// }
    /// let bytes = buf.to_safetensors_bytes().unwrap();
    /// assert_eq!(ReplayBuffer::from_safetensors_bytes(&bytes).unwrap(), buf);
    /// ```
    pub fn to_safetensors_bytes(&self) -> Result<Vec<u8>, DqnError> {
        use safetensors::Dtype;
        use safetensors::tensor::TensorView;
        let bad = |e: safetensors::SafeTensorError| DqnError::BadCheckpoint {
            path: std::path::PathBuf::from("<replay buffer>"),
            reason: e.to_string(),
        };
        let len = self.len();
        let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let actions: Vec<u8> = self
            .actions
            .iter()
            .flat_map(|&a| (a as i64).to_le_bytes())
            .collect();
        let flags = |v: &[bool]| v.iter().map(|&b| b as u8).collect::<Vec<u8>>();
        let tensors: [(&str, Dtype, Vec<usize>, Vec<u8>); 6] = [
            ("obs", Dtype::F32, vec![len, self.obs_dim], f32s(&self.obs)),
            (
                "next_obs",
                Dtype::F32,
                vec![len, self.obs_dim],
                f32s(&self.next_obs),
            ),
            ("actions", Dtype::I64, vec![len], actions),
            ("rewards", Dtype::F32, vec![len], f32s(&self.rewards)),
            ("terminated", Dtype::U8, vec![len], flags(&self.terminated)),
            ("truncated", Dtype::U8, vec![len], flags(&self.truncated)),
        ];
        let views = tensors
            .iter()
            .map(|(name, dtype, shape, data)| {
                TensorView::new(*dtype, shape.clone(), data).map(|v| (name.to_string(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(bad)?;
        let meta = std::collections::HashMap::from([
            ("format".to_string(), REPLAY_FORMAT.to_string()),
            ("capacity".to_string(), self.capacity.to_string()),
            ("obs_dim".to_string(), self.obs_dim.to_string()),
            ("pos".to_string(), self.pos.to_string()),
            ("total_pushed".to_string(), self.total_pushed.to_string()),
        ]);
        let mut bytes = safetensors::serialize(views, Some(meta)).map_err(bad)?;
        sort_header_metadata(&mut bytes);
        Ok(bytes)
    }

    /// Reads a buffer written by [`to_safetensors_bytes`](Self::to_safetensors_bytes).
    /// Anything inconsistent (a missing tensor or field, a wrong dtype or shape, `len >
    /// capacity`, a write position that a buffer of that length cannot have, a non-finite
    /// value) is a [`DqnError::BadCheckpoint`].
    pub fn from_safetensors_bytes(bytes: &[u8]) -> Result<Self, DqnError> {
        use safetensors::{Dtype, SafeTensors};
        let bad = |reason: String| DqnError::BadCheckpoint {
            path: std::path::PathBuf::from("<replay buffer>"),
            reason,
        };
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| bad(format!("not safetensors: {e}")))?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let field = |k: &str| -> Result<u64, DqnError> {
            meta.get(k)
                .ok_or_else(|| bad(format!("metadata lacks `{k}`")))?
                .parse::<u64>()
                .map_err(|e| bad(format!("metadata `{k}`: {e}")))
        };
        if meta.get("format").map(String::as_str) != Some(REPLAY_FORMAT) {
            return Err(bad(format!(
                "format {:?}, expected `{REPLAY_FORMAT}`",
                meta.get("format")
            )));
        }
        let to_usize = |k: &str| -> Result<usize, DqnError> {
            usize::try_from(field(k)?).map_err(|_| bad(format!("`{k}` does not fit usize")))
        };
        let (capacity, obs_dim, pos) = (
            to_usize("capacity")?,
            to_usize("obs_dim")?,
            to_usize("pos")?,
        );
        let total_pushed = field("total_pushed")?;
        let mut buf = ReplayBuffer::new(capacity, obs_dim)?;
        let tensor = |name: &str, dtype: Dtype| -> Result<(Vec<usize>, &[u8]), DqnError> {
            let v = st
                .tensor(name)
                .map_err(|e| bad(format!("tensor `{name}`: {e}")))?;
            if v.dtype() != dtype {
                return Err(bad(format!(
                    "tensor `{name}` is {:?}, expected {dtype:?}",
                    v.dtype()
                )));
            }
            Ok((v.shape().to_vec(), v.data()))
        };
        let (shape, _) = tensor("actions", Dtype::I64)?;
        let len = *shape.first().unwrap_or(&usize::MAX);
        if shape.len() != 1 || len > capacity {
            return Err(bad(format!(
                "`actions` has shape {shape:?}, capacity {capacity}"
            )));
        }
        let expect_pos = if len < capacity { len % capacity } else { pos };
        if pos >= capacity || pos != expect_pos || total_pushed < len as u64 {
            return Err(bad(format!(
                "write position {pos} / total {total_pushed} impossible for {len} of {capacity}"
            )));
        }
        let f32s = |name: &str, want: &[usize]| -> Result<Vec<f32>, DqnError> {
            let (shape, data) = tensor(name, Dtype::F32)?;
            if shape != want {
                return Err(bad(format!(
                    "`{name}` has shape {shape:?}, expected {want:?}"
                )));
            }
            let v: Vec<f32> = data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if !v.iter().all(|x| x.is_finite()) {
                return Err(bad(format!("`{name}` holds a non-finite value")));
            }
            Ok(v)
        };
        let flags = |name: &str| -> Result<Vec<bool>, DqnError> {
            let (shape, data) = tensor(name, Dtype::U8)?;
            if shape != [len] || data.iter().any(|&b| b > 1) {
                return Err(bad(format!("`{name}` is not {len} flags of 0 or 1")));
            }
            Ok(data.iter().map(|&b| b == 1).collect())
        };
        buf.obs = f32s("obs", &[len, obs_dim])?;
        buf.next_obs = f32s("next_obs", &[len, obs_dim])?;
        buf.rewards = f32s("rewards", &[len])?;
        buf.actions = tensor("actions", Dtype::I64)?
            .1
            .chunks_exact(8)
            .map(|c| {
                let a = i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
                usize::try_from(a).map_err(|_| bad(format!("negative action {a}")))
            })
            .collect::<Result<_, _>>()?;
        buf.terminated = flags("terminated")?;
        buf.truncated = flags("truncated")?;
        buf.pos = pos;
        buf.total_pushed = total_pushed;
        Ok(buf)
    }
}
