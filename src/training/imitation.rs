//! Imitation of a local selection rule by a selection network (DAgger; not in the paper, an
//! option for issue 14's scale goal).
//!
//! Every fine-tune of the shipped cooperative network by Q-learning at 10 herders × 100 targets
//! made it slower (docs/REPRODUCTION.md §4), while the local Voronoi rule, which uses only what
//! the network senses (its `m̂` sensed targets and its sensed other herder), gathers the flock
//! from the outside in. This trains a network of the same shape and inputs to choose as a
//! teacher rule does, by DAgger (Ross, Gordon & Bagnell 2011): round 0 records the teacher's
//! own episodes, every later round runs the current network and records, at the states *it*
//! visits, what the teacher would have chosen; after each round the network is trained by
//! cross-entropy (its outputs as logits) on everything recorded so far. The network's greedy
//! choice is its argmax, so it runs under every selector wrapper a Q-network runs under.
//!
//! Deterministic: episode `e` of round `r` of scenario `s` is
//! `episode_rng(seed, (r·E + e) | s << 56 | stream::IMITATION)`, the episodes of a round are
//! collected in parallel but concatenated in order, the network starts from
//! [`PlainMlp::seeded_uniform`]`(shape, seed)`, minibatches come from a `ChaCha8Rng`, and libtorch
//! runs on one thread: the same config gives the same bytes on any thread count.

use anyhow::{Result, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shepherd_sim::rand::SeedableRng;
use shepherd_sim::rand::seq::SliceRandom;
use shepherd_sim::rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::env::{
    EnvConfig, HerderView, MlpDriver, MlpSelector, ShepherdingEnv, TargetSelector, episode_rng,
    stream,
};
use crate::mlp::{Linear, PlainMlp};
use crate::policy::SelectorKind;

/// One scenario the data is recorded on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImitationScenario {
    /// The episodes' configuration (herders, targets, disc, sensing, horizon); validation's
    /// `n_w = 1` is used whatever `selection_window` says.
    pub env: EnvConfig,
    /// Episodes recorded per round.
    pub episodes_per_round: u64,
    /// Record every this many steps (all herders' observations at that step).
    pub record_every: u64,
    /// This scenario's teacher, if not [`ImitationConfig::teacher`]: a [`SelectorKind`] name,
    /// `learned` (the shipped cooperative network) or a selection network's `.safetensors`
    /// file (not in the paper: a network teacher makes the student copy that network here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<String>,
}

/// The teacher named `name` (see [`ImitationScenario::teacher`]) for episodes of `env`.
fn build_teacher(name: &str, env: &EnvConfig, seed: u64) -> Result<Box<dyn TargetSelector>> {
    if let Ok(kind) = SelectorKind::parse(name) {
        return Ok(kind.build(seed));
    }
    let net = if name == "learned" {
        crate::policy::pretrained::cooperative_network()?
    } else {
        PlainMlp::from_safetensors_file(name).map_err(|e| {
            anyhow::anyhow!("teacher '{name}': not a selector name, `learned` or a network ({e})")
        })?
    };
    Ok(Box::new(MlpSelector::new(net, env.n_hat, env.m_hat)?))
}

/// What [`imitate`] does.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImitationConfig {
    /// Where the data comes from (at least one).
    pub scenarios: Vec<ImitationScenario>,
    /// The rule imitated (a [`SelectorKind`] name; the local ones use only what is sensed).
    pub teacher: String,
    /// DAgger rounds (round 0: the teacher acts; later rounds: the network acts).
    pub rounds: u32,
    /// Passes over all the data recorded so far after each round.
    pub epochs: u32,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Hidden layer widths (the shipped cooperative network: 512, 256).
    pub hidden: Vec<usize>,
    /// The network is trained on `input_scale ·` observation (positions of order 1), and the
    /// scale is then folded into its first layer ([`PlainMlp::with_input_scale`]): the network
    /// written takes raw observations like every other selection network.
    pub input_scale: f32,
    /// Extra passes over all the data after the last round, at a tenth of the learning rate.
    pub final_epochs: u32,
    /// Seed of the episodes, the initial weights and the minibatches.
    pub seed: u64,
    /// Worker threads recording episodes (results do not depend on it).
    pub threads: usize,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        let mut env = crate::env::Scenario::Large10h100t.config();
        env.sensing = crate::env::Sensing::NearestOwnOutsideGoal;
        ImitationConfig {
            scenarios: vec![ImitationScenario {
                env,
                episodes_per_round: 8,
                record_every: 10,
                teacher: None,
            }],
            teacher: "local-voronoi".into(),
            rounds: 4,
            epochs: 4,
            batch_size: 512,
            learning_rate: 1e-3,
            hidden: vec![512, 256],
            input_scale: 1.0 / 60.0,
            final_epochs: 0,
            seed: 0,
            threads: 1,
        }
    }
}

impl ImitationConfig {
    /// Checks every field (names the field on error).
    pub fn validate(&self) -> Result<()> {
        if self.scenarios.is_empty() {
            bail!("scenarios must not be empty");
        }
        if self.threads == 0 || self.threads > 4096 {
            bail!("threads must be in 1..=4096, got {}", self.threads);
        }
        let (n_hat, m_hat) = (self.scenarios[0].env.n_hat, self.scenarios[0].env.m_hat);
        for (k, s) in self.scenarios.iter().enumerate() {
            s.env.validate()?;
            if (s.env.n_hat, s.env.m_hat) != (n_hat, m_hat) {
                bail!(
                    "scenarios[{k}].env senses (n̂, m̂) = ({}, {}), scenario 0 ({n_hat}, {m_hat}): one network needs one observation shape",
                    s.env.n_hat,
                    s.env.m_hat
                );
            }
            if s.episodes_per_round == 0 || s.episodes_per_round > 1 << 20 {
                bail!(
                    "scenarios[{k}].episodes_per_round must be in 1..=2^20, got {}",
                    s.episodes_per_round
                );
            }
            if s.record_every == 0 {
                bail!("scenarios[{k}].record_every must be at least 1");
            }
        }
        if self.scenarios.len() > 16 {
            bail!("scenarios: at most 16, got {}", self.scenarios.len());
        }
        SelectorKind::parse(&self.teacher).map_err(|e| anyhow::anyhow!("teacher: {e}"))?;
        for (k, s) in self.scenarios.iter().enumerate() {
            if let Some(t) = &s.teacher {
                build_teacher(t, &s.env, 0)
                    .map_err(|e| anyhow::anyhow!("scenarios[{k}].teacher: {e}"))?;
            }
        }
        if self.rounds == 0 || self.rounds > 1000 {
            bail!("rounds must be in 1..=1000, got {}", self.rounds);
        }
        if self.epochs > 10_000 || self.final_epochs > 10_000 {
            bail!(
                "epochs and final_epochs must be at most 10000, got {} and {}",
                self.epochs,
                self.final_epochs
            );
        }
        let sc = self.input_scale;
        if !(sc.is_finite() && sc > 0.0) {
            bail!("input_scale must be finite and > 0, got {sc}");
        }
        if self.batch_size == 0 || self.batch_size > 1 << 20 {
            bail!("batch_size must be in 1..=2^20, got {}", self.batch_size);
        }
        let lr = self.learning_rate;
        if !(lr.is_finite() && lr > 0.0) {
            bail!("learning_rate must be finite and > 0, got {lr}");
        }
        if self.hidden.contains(&0) || self.hidden.iter().any(|&h| h > 1 << 16) {
            bail!("hidden widths must be in 1..=65536, got {:?}", self.hidden);
        }
        Ok(())
    }

    /// `[2(n̂ + m̂), hidden.., m̂]`.
    pub fn shape(&self) -> Vec<usize> {
        let e = &self.scenarios[0].env;
        let mut s = vec![2 * (e.n_hat + e.m_hat)];
        s.extend(&self.hidden);
        s.push(e.m_hat);
        s
    }
}

/// Recorded decisions: observations (row-major, `obs_dim` each) and the teacher's slot.
#[derive(Debug, Clone, Default)]
pub struct Demonstrations {
    /// Observation length.
    pub obs_dim: usize,
    /// `len · obs_dim` values.
    pub obs: Vec<f32>,
    /// The teacher's choice as an index into the sensed targets.
    pub labels: Vec<i64>,
}

impl Demonstrations {
    /// Number of recorded decisions.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    fn extend(&mut self, other: Demonstrations) {
        self.obs.extend(other.obs);
        self.labels.extend(other.labels);
    }
}

/// Acts with the student (or the teacher when there is none) and records the teacher's choice
/// at every `record_every`-th query round.
struct Recorder {
    teacher: Box<dyn TargetSelector>,
    student: Option<MlpSelector>,
    record_every: u64,
    calls: u64,
    data: Demonstrations,
    teacher_out: Vec<Option<usize>>,
    /// Decisions where the student chose as the teacher did, and all decisions.
    agree: (u64, u64),
}

impl TargetSelector for Recorder {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let mut out = [None];
        self.select_all(std::slice::from_ref(view), &mut out);
        out[0]
    }

    fn select_all(&mut self, views: &[HerderView<'_>], out: &mut [Option<usize>]) {
        self.teacher_out.resize(views.len(), None);
        self.teacher.select_all(views, &mut self.teacher_out);
        let record = self.calls.is_multiple_of(self.record_every);
        self.calls += 1;
        for (j, v) in views.iter().enumerate() {
            let t = self.teacher_out[j];
            let slot = t.and_then(|t| v.visible_targets.iter().position(|&i| i == t));
            if record && let Some(slot) = slot {
                self.data.obs.extend_from_slice(v.obs);
                self.data.labels.push(slot as i64);
            }
            out[j] = match &mut self.student {
                Some(s) => {
                    let c = s.select(v);
                    self.agree.0 += u64::from(c == t);
                    self.agree.1 += 1;
                    c
                }
                None => t,
            };
        }
    }
}

/// One round's report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImitationRound {
    /// Round index (0: the teacher acted).
    pub round: u32,
    /// Decisions recorded this round.
    pub recorded: usize,
    /// All decisions recorded so far.
    pub total: usize,
    /// Fraction of this round's decisions where the acting network chose as the teacher
    /// (`None` in round 0).
    pub agreement: Option<f64>,
    /// Mean steps of this round's recorded episodes (`N_h` for a failure), per scenario.
    pub episode_steps: Vec<f64>,
    /// Mean cross-entropy of the last epoch.
    pub loss: f64,
    /// Fraction of all recorded decisions the trained network labels as the teacher.
    pub train_accuracy: f64,
}

fn record_episode(
    cfg: &ImitationConfig,
    k: usize,
    round: u32,
    e: u64,
    student: Option<&PlainMlp>,
    driver: &MlpDriver,
) -> Result<(Demonstrations, u64, (u64, u64))> {
    let s = &cfg.scenarios[k];
    let env_cfg = EnvConfig {
        selection_window: 1,
        ..s.env
    };
    let teacher = build_teacher(
        s.teacher.as_deref().unwrap_or(&cfg.teacher),
        &env_cfg,
        cfg.seed ^ e,
    )?;
    let student = student
        .map(|n| MlpSelector::new(n.clone(), env_cfg.n_hat, env_cfg.m_hat))
        .transpose()?;
    let mut rec = Recorder {
        teacher,
        student,
        record_every: s.record_every,
        calls: 0,
        data: Demonstrations {
            obs_dim: 2 * (env_cfg.n_hat + env_cfg.m_hat),
            ..Default::default()
        },
        teacher_out: Vec::new(),
        agree: (0, 0),
    };
    let mut env = ShepherdingEnv::new(env_cfg, driver.clone())?;
    let index = (u64::from(round) * s.episodes_per_round + e) | ((k as u64) << 56);
    env.reset_with(episode_rng(cfg.seed, index | stream::IMITATION), None)?;
    let r = env.run_episode(&mut rec, index)?;
    let steps = r.settling_time.unwrap_or(env_cfg.horizon);
    Ok((rec.data, steps, rec.agree))
}

/// The network as libtorch leaves `(weight [out, in], bias [out])` per layer.
fn to_tensors(net: &PlainMlp) -> Vec<(Tensor, Tensor)> {
    net.layers()
        .iter()
        .map(|l| {
            let w = Tensor::from_slice(&l.weight)
                .reshape([l.out_dim as i64, l.in_dim as i64])
                .set_requires_grad(true);
            let b = Tensor::from_slice(&l.bias).set_requires_grad(true);
            (w, b)
        })
        .collect()
}

fn from_tensors(params: &[(Tensor, Tensor)], like: &PlainMlp) -> Result<PlainMlp> {
    let mut layers = Vec::new();
    for ((w, b), l) in params.iter().zip(like.layers()) {
        let w: Vec<f32> = Vec::try_from(w.detach().flatten(0, -1))?;
        let b: Vec<f32> = Vec::try_from(b.detach())?;
        layers.push(Linear::new(l.in_dim, l.out_dim, w, b)?);
    }
    Ok(PlainMlp::new(layers, like.activation())?)
}

fn logits(params: &[(Tensor, Tensor)], x: &Tensor) -> Tensor {
    let mut h = x.shallow_clone();
    for (i, (w, b)) in params.iter().enumerate() {
        h = h.matmul(&w.tr()) + b;
        if i + 1 < params.len() {
            h = h.relu();
        }
    }
    h
}

/// Adam state for the leaves.
struct Adam {
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: i32,
    lr: f64,
}

impl Adam {
    fn new(params: &[(Tensor, Tensor)], lr: f64) -> Self {
        let z = |p: &Tensor| p.zeros_like();
        let flat: Vec<&Tensor> = params.iter().flat_map(|(w, b)| [w, b]).collect();
        Adam {
            m: flat.iter().map(|p| z(p)).collect(),
            v: flat.iter().map(|p| z(p)).collect(),
            t: 0,
            lr,
        }
    }

    fn step(&mut self, params: &mut [(Tensor, Tensor)]) {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
        self.t += 1;
        let c1 = 1.0 - b1.powi(self.t);
        let c2 = 1.0 - b2.powi(self.t);
        tch::no_grad(|| {
            let flat = params.iter_mut().flat_map(|(w, b)| [w, b]);
            for (k, p) in flat.enumerate() {
                let g = p.grad();
                self.m[k] = &self.m[k] * b1 + &g * (1.0 - b1);
                self.v[k] = &self.v[k] * b2 + (&g * &g) * (1.0 - b2);
                let upd = (&self.m[k] / c1) / ((&self.v[k] / c2).sqrt() + eps) * self.lr;
                let _ = p.f_sub_(&upd);
                let _ = p.grad().zero_();
            }
        });
    }
}

/// Trains `params` for `epochs` passes over `data`; returns the last epoch's mean loss.
fn train_epochs(
    params: &mut [(Tensor, Tensor)],
    adam: &mut Adam,
    data: &Demonstrations,
    epochs: u32,
    batch: usize,
    scale: f32,
    rng: &mut ChaCha8Rng,
) -> Result<f64> {
    let n = data.len();
    let d = data.obs_dim;
    let mut order: Vec<usize> = (0..n).collect();
    let mut last = 0.0;
    let mut xb = Vec::with_capacity(batch * d);
    let mut yb = Vec::with_capacity(batch);
    for _ in 0..epochs {
        order.shuffle(rng);
        let (mut sum, mut count) = (0.0, 0usize);
        for chunk in order.chunks(batch) {
            xb.clear();
            yb.clear();
            for &i in chunk {
                xb.extend(data.obs[i * d..(i + 1) * d].iter().map(|&v| v * scale));
                yb.push(data.labels[i]);
            }
            let x = Tensor::from_slice(&xb).reshape([chunk.len() as i64, d as i64]);
            let y = Tensor::from_slice(&yb);
            let loss = logits(params, &x).cross_entropy_for_logits(&y);
            loss.backward();
            adam.step(params);
            sum += loss.double_value(&[]) * chunk.len() as f64;
            count += chunk.len();
        }
        last = sum / count.max(1) as f64;
    }
    Ok(last)
}

/// Fraction of `data` on which `net`'s argmax equals the label.
pub fn accuracy(net: &PlainMlp, data: &Demonstrations) -> Result<f64> {
    if data.is_empty() {
        return Ok(0.0);
    }
    let d = data.obs_dim;
    let mut s = crate::mlp::Scratch::default();
    let mut hit = 0usize;
    for (x, &y) in data.obs.chunks_exact(d).zip(&data.labels) {
        hit += usize::from(net.argmax_with(x, &mut s)? as i64 == y);
    }
    Ok(hit as f64 / data.len() as f64)
}

/// Runs DAgger (see the module docs) with `driver` as every herder's driving layer.
/// `on_round` is called after each round with its report and the network; returning `false`
/// stops early. Returns the last network.
pub fn imitate(
    cfg: &ImitationConfig,
    driver: &MlpDriver,
    mut on_round: impl FnMut(&ImitationRound, &PlainMlp) -> Result<bool>,
) -> Result<PlainMlp> {
    cfg.validate()?;
    tch::set_num_threads(1);
    let shape = cfg.shape();
    // The network on scaled inputs (trained) and `net`, the same on raw observations.
    let init = PlainMlp::seeded_uniform(&shape, cfg.seed)?;
    let mut params = to_tensors(&init);
    let mut adam = Adam::new(&params, cfg.learning_rate);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()?;
    let mut data = Demonstrations {
        obs_dim: shape[0],
        ..Default::default()
    };
    let mut net = init.clone();
    for round in 0..cfg.rounds {
        let student = (round > 0).then_some(&net);
        let mut recorded = 0;
        let mut agree = (0u64, 0u64);
        let mut episode_steps = Vec::new();
        for (k, s) in cfg.scenarios.iter().enumerate() {
            let per: Vec<(Demonstrations, u64, (u64, u64))> = pool.install(|| {
                (0..s.episodes_per_round)
                    .into_par_iter()
                    .map(|e| record_episode(cfg, k, round, e, student, driver))
                    .collect::<Result<_>>()
            })?;
            let steps: u64 = per.iter().map(|p| p.1).sum();
            episode_steps.push(steps as f64 / per.len() as f64);
            for (d, _, a) in per {
                recorded += d.len();
                agree.0 += a.0;
                agree.1 += a.1;
                data.extend(d);
            }
        }
        let loss = train_epochs(
            &mut params,
            &mut adam,
            &data,
            cfg.epochs,
            cfg.batch_size,
            cfg.input_scale,
            &mut rng,
        )?;
        let last = round + 1 == cfg.rounds;
        let loss = if last && cfg.final_epochs > 0 {
            adam.lr = cfg.learning_rate / 10.0;
            train_epochs(
                &mut params,
                &mut adam,
                &data,
                cfg.final_epochs,
                cfg.batch_size,
                cfg.input_scale,
                &mut rng,
            )?
        } else {
            loss
        };
        net = from_tensors(&params, &init)?.with_input_scale(cfg.input_scale)?;
        let report = ImitationRound {
            round,
            recorded,
            total: data.len(),
            agreement: (agree.1 > 0).then(|| agree.0 as f64 / agree.1 as f64),
            episode_steps,
            loss,
            train_accuracy: accuracy(&net, &data)?,
        };
        if !on_round(&report, &net)? {
            break;
        }
    }
    Ok(net)
}
