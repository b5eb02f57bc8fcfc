//! Evolution strategies on a selection network's last layers (not in the paper; an option).
//!
//! Issue 14's fine-tunes by Q-learning at 10 herders × 100 targets all made the shipped network
//! slower (docs/REPRODUCTION.md §4): the values of the 5 sensed targets differ by less than the
//! regression's error. This optimises the quantity the scale goal is judged by instead, the
//! steps until every target has settled (`τ*`, or `N_h` for an episode that fails), by the
//! natural-evolution-strategies gradient of Salimans et al. (2017): antithetic Gaussian
//! perturbations `θ ± σε` of the last `layers` layers' weights and biases, each pair scored on
//! the same episodes (common random numbers), centred-rank fitness shaping, and Adam.
//!
//! Deterministic: perturbation `k` of iteration `t` comes from
//! `episode_rng(seed, (t·P + k) | stream::PERTURBATION)`, the episodes of iteration `t` are
//! validation episodes `t·E .. (t+1)·E` of `seed`, and members are scored in parallel but
//! combined in a fixed order, so the same config gives the same network on any thread count.

use anyhow::{Result, bail};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::{
    EnvConfig, HysteresisSelector, MlpDriver, ValidationConfig, episode_rng, stream,
    validation_episode,
};
use crate::mlp::{Linear, PlainMlp};

/// What [`es_finetune`] does; `Default` is the run of docs/REPRODUCTION.md §4 but for `env`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EsConfig {
    /// The training episodes' scenario (every member is scored on it with `n_w = 1`).
    pub env: EnvConfig,
    /// The switching margin of the selector being tuned (`validate --switch-margin`).
    pub switch_margin: f32,
    /// Antithetic pairs per iteration (`2·population` networks are scored).
    pub population: usize,
    /// Standard deviation `σ` of the perturbation, in weight units.
    pub noise_std: f64,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Episodes each member is scored on (the same for every member of an iteration).
    pub episodes_per_member: u64,
    /// Iterations (gradient steps).
    pub iterations: u64,
    /// How many of the last layers are perturbed (1: the output layer only).
    pub layers: usize,
    /// Seed of the episodes and of the perturbations.
    pub seed: u64,
    /// Worker threads scoring members (results do not depend on it).
    pub threads: usize,
}

impl Default for EsConfig {
    fn default() -> Self {
        EsConfig {
            env: crate::env::Scenario::Large10h100t.config(),
            switch_margin: 0.9,
            population: 8,
            noise_std: 0.02,
            learning_rate: 2e-3,
            episodes_per_member: 2,
            iterations: 40,
            layers: 1,
            seed: 0,
            threads: 1,
        }
    }
}

/// One iteration's scores (mean steps to settle; a failed episode counts `N_h`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EsIteration {
    /// Iteration index (0-based).
    pub iteration: u64,
    /// The network before this iteration's step, on this iteration's episodes.
    pub center_cost: f64,
    /// Mean over the `2·population` perturbed networks.
    pub population_cost: f64,
    /// The best perturbed network's cost.
    pub best_cost: f64,
    /// Fraction of the center's episodes that succeeded.
    pub center_success: f64,
}

impl EsConfig {
    /// Checks every field (names the field on error).
    pub fn validate(&self) -> Result<()> {
        self.env.validate()?;
        let m = self.switch_margin;
        if !(m.is_finite() && (0.0..=1.0).contains(&m)) {
            bail!("switch_margin must be in [0, 1], got {m}");
        }
        if self.threads == 0 || self.threads > 4096 {
            bail!("threads must be in 1..=4096, got {}", self.threads);
        }
        if self.population == 0 || self.population > 10_000 {
            bail!("population must be in 1..=10000, got {}", self.population);
        }
        for (f, v) in [
            ("noise_std", self.noise_std),
            ("learning_rate", self.learning_rate),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{f} must be finite and > 0, got {v}");
            }
        }
        if self.episodes_per_member == 0 || self.episodes_per_member > 1 << 20 {
            bail!(
                "episodes_per_member must be in 1..=2^20, got {}",
                self.episodes_per_member
            );
        }
        if self.iterations > 1 << 30 {
            bail!("iterations must be at most 2^30, got {}", self.iterations);
        }
        if self.layers == 0 {
            bail!("layers must be at least 1");
        }
        Ok(())
    }
}

/// The tuned parameters: the last `layers` layers' weights and biases, flattened in order.
fn flatten(net: &PlainMlp, layers: usize) -> Vec<f64> {
    let all = net.layers();
    all[all.len() - layers..]
        .iter()
        .flat_map(|l| l.weight.iter().chain(&l.bias).map(|&v| v as f64))
        .collect()
}

/// `net` with its last layers' parameters replaced by `theta` (in [`flatten`]'s order).
fn with_params(net: &PlainMlp, layers: usize, theta: &[f64]) -> Result<PlainMlp> {
    let all = net.layers();
    let keep = all.len() - layers;
    let mut out: Vec<Linear> = all[..keep].to_vec();
    let mut at = 0;
    for l in &all[keep..] {
        let (nw, nb) = (l.weight.len(), l.bias.len());
        let w = theta[at..at + nw].iter().map(|&v| v as f32).collect();
        let b = theta[at + nw..at + nw + nb]
            .iter()
            .map(|&v| v as f32)
            .collect();
        at += nw + nb;
        out.push(Linear::new(l.in_dim, l.out_dim, w, b)?);
    }
    Ok(PlainMlp::new(out, net.activation())?)
}

/// Mean steps to settle (`N_h` for a failure) and success rate of `net` on validation episodes
/// `first .. first + count` of `(cfg, seed)`, with the margin rule and `driver`.
pub fn episode_cost(
    net: &PlainMlp,
    cfg: &EnvConfig,
    margin: f32,
    driver: &MlpDriver,
    seed: u64,
    first: u64,
    count: u64,
) -> Result<(f64, f64)> {
    let v = ValidationConfig {
        seed,
        threads: 1,
        ..Default::default()
    };
    let mut cost = 0.0;
    let mut wins = 0.0;
    for i in first..first + count {
        let sel = HysteresisSelector::new(net.clone(), cfg.n_hat, cfg.m_hat, f64::from(margin))?;
        let r = validation_episode(cfg, &v, i, sel, driver.clone())?;
        cost += r.settling_time.unwrap_or(cfg.horizon) as f64;
        wins += f64::from(u8::from(r.success));
    }
    Ok((cost / count as f64, wins / count as f64))
}

/// [`episode_cost`] over validation episodes `0 .. episodes` of `(cfg, seed)`, one episode per
/// task on `pool`, averaged in episode order (so the result does not depend on the pool's size):
/// `(mean steps to settle, success rate)`; NaN for `episodes = 0`.
pub fn mean_episode_cost(
    pool: &rayon::ThreadPool,
    net: &PlainMlp,
    cfg: &EnvConfig,
    margin: f32,
    driver: &MlpDriver,
    seed: u64,
    episodes: u64,
) -> Result<(f64, f64)> {
    let per: Vec<(f64, f64)> = pool.install(|| {
        (0..episodes)
            .into_par_iter()
            .map(|i| episode_cost(net, cfg, margin, driver, seed, i, 1))
            .collect::<Result<_>>()
    })?;
    let n = per.len() as f64;
    Ok((
        per.iter().map(|p| p.0).sum::<f64>() / n,
        per.iter().map(|p| p.1).sum::<f64>() / n,
    ))
}

/// Centred ranks of `costs` (the lowest cost gets +0.5, the highest −0.5; ties share by order).
fn centred_utilities(costs: &[f64]) -> Vec<f64> {
    let n = costs.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]).then(a.cmp(&b)));
    let mut u = vec![0.0; n];
    for (rank, &i) in order.iter().enumerate() {
        u[i] = if n > 1 {
            rank as f64 / (n - 1) as f64 - 0.5
        } else {
            0.0
        };
    }
    u
}

/// Fine-tunes `init` by evolution strategies (see the module docs). `on_iteration` is called
/// after every step with the iteration's scores and the network after the step; returning
/// `false` stops early. Returns the last network.
pub fn es_finetune(
    cfg: &EsConfig,
    init: &PlainMlp,
    driver: &MlpDriver,
    mut on_iteration: impl FnMut(&EsIteration, &PlainMlp) -> Result<bool>,
) -> Result<PlainMlp> {
    cfg.validate()?;
    if cfg.layers > init.layers().len() {
        bail!(
            "layers is {} but the network has {}",
            cfg.layers,
            init.layers().len()
        );
    }
    let env = EnvConfig {
        selection_window: 1,
        ..cfg.env
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()?;
    let mut theta = flatten(init, cfg.layers);
    let (mut m, mut v) = (vec![0.0; theta.len()], vec![0.0; theta.len()]);
    let (beta1, beta2) = (0.9f64, 0.999f64);
    let e = cfg.episodes_per_member;
    let pairs = cfg.population;
    let mut net = init.clone();
    for it in 0..cfg.iterations {
        let noises: Vec<Vec<f64>> = (0..pairs as u64)
            .map(|k| {
                let mut rng = episode_rng(cfg.seed, (it * pairs as u64 + k) | stream::PERTURBATION);
                (0..theta.len())
                    .map(|_| StandardNormal.sample(&mut rng))
                    .collect()
            })
            .collect();
        // Member 0 is the center; member 1 + 2k is θ + σε_k, 2 + 2k is θ − σε_k.
        let members: Vec<PlainMlp> = std::iter::once(Ok(net.clone()))
            .chain(noises.iter().flat_map(|eps| {
                [1.0, -1.0].map(|sign| {
                    let p: Vec<f64> = theta
                        .iter()
                        .zip(eps)
                        .map(|(t, n)| t + sign * cfg.noise_std * n)
                        .collect();
                    with_params(init, cfg.layers, &p)
                })
            }))
            .collect::<Result<_>>()?;
        let scores: Vec<(f64, f64)> = pool.install(|| {
            members
                .par_iter()
                .map(|n| episode_cost(n, &env, cfg.switch_margin, driver, cfg.seed, it * e, e))
                .collect::<Result<_>>()
        })?;
        let costs: Vec<f64> = scores[1..].iter().map(|s| s.0).collect();
        let u = centred_utilities(&costs);
        let scale = 1.0 / (2.0 * pairs as f64 * cfg.noise_std);
        let t = (it + 1) as i32;
        for (i, th) in theta.iter_mut().enumerate() {
            let g: f64 = noises
                .iter()
                .enumerate()
                .map(|(k, eps)| (u[2 * k] - u[2 * k + 1]) * eps[i])
                .sum::<f64>()
                * scale;
            m[i] = beta1 * m[i] + (1.0 - beta1) * g;
            v[i] = beta2 * v[i] + (1.0 - beta2) * g * g;
            let mh = m[i] / (1.0 - beta1.powi(t));
            let vh = v[i] / (1.0 - beta2.powi(t));
            *th += cfg.learning_rate * mh / (vh.sqrt() + 1e-8);
        }
        net = with_params(init, cfg.layers, &theta)?;
        let report = EsIteration {
            iteration: it,
            center_cost: scores[0].0,
            population_cost: costs.iter().sum::<f64>() / costs.len() as f64,
            best_cost: costs.iter().copied().fold(f64::INFINITY, f64::min),
            center_success: scores[0].1,
        };
        if !on_iteration(&report, &net)? {
            break;
        }
    }
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utilities_rank_low_costs_high_and_sum_to_zero() {
        let u = centred_utilities(&[30.0, 10.0, 20.0]);
        assert_eq!(u, vec![-0.5, 0.5, 0.0]);
        assert_eq!(centred_utilities(&[5.0]), vec![0.0]);
    }

    #[test]
    fn params_round_trip_through_the_last_layers() {
        let net = PlainMlp::seeded_uniform(&[4, 8, 3], 1).unwrap();
        for layers in 1..=2 {
            let theta = flatten(&net, layers);
            let back = with_params(&net, layers, &theta).unwrap();
            assert_eq!(back, net);
        }
        let mut theta = flatten(&net, 1);
        theta[0] += 1.0;
        let moved = with_params(&net, 1, &theta).unwrap();
        assert_ne!(moved.layers()[1], net.layers()[1]);
        assert_eq!(moved.layers()[0], net.layers()[0]);
    }
}
