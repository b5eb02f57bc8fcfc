//! How much of the selection network's middle layer a step-to-step bound could skip.
//!
//! The middle layer (512 → 256) of the shipped selection networks is most of a learned rollout's
//! arithmetic, and after its ReLU most of its outputs are zero. Between two consecutive steps of
//! one herder the first layer's output `h` moves a little; for output `j`,
//! `z_j(t) ≤ z_j(t₀) + ‖w_j‖₂ · Σ_{s ∈ (t₀, t]} ‖h(s) − h(s−1)‖₂` (Cauchy–Schwarz and the
//! triangle inequality), so an output computed negative at `t₀` stays provably negative, and its
//! ReLU zero, until the bound reaches zero. This probe runs 2h5t validation episodes with the
//! shipped networks and counts, per herder per step, how many outputs that bound leaves to
//! compute (the rest would be written as the exact zero they are). Analysis only, in f64, with
//! no rounding allowance; it changes nothing.
//!
//! `cargo run --release -p shepherd-policy --example screening_probe -- [episodes] [network]`
//! (network: `cooperative` (default), `multiscale`, `large_scale`, `selection`).

use std::sync::Mutex;

use shepherd_env::plain_mlp::PlainMlp;
use shepherd_env::{
    HerderView, MlpDriver, MlpSelector, Scenario, TargetSelector, ValidationConfig, validate,
};
use shepherd_policy::pretrained;

#[derive(Default, Debug)]
struct Counts {
    forwards: u64,
    positive: u64,
    computed: u64,
    groups8: u64,
    blocks64: u64,
    /// How often each output was left to compute.
    per_output: Vec<u64>,
    /// Outputs in this order (most often computed first) when counting groups.
    order: Vec<usize>,
}

static COUNTS: Mutex<Counts> = Mutex::new(Counts {
    forwards: 0,
    positive: 0,
    computed: 0,
    groups8: 0,
    blocks64: 0,
    per_output: Vec::new(),
    order: Vec::new(),
});

struct Probe {
    inner: MlpSelector,
    net: PlainMlp,
    col_norm: Vec<f64>,
    herders: Vec<Option<Track>>,
}

/// One herder's history: previous `h`, the cumulative path length of `h`, and each output's
/// value and the path length when it was last computed.
#[derive(Clone)]
struct Track {
    prev: Vec<f64>,
    path: f64,
    zref: Vec<f64>,
    pref: Vec<f64>,
}

impl Probe {
    fn new(net: PlainMlp, n_hat: usize, m_hat: usize, herders: usize) -> Self {
        let l2 = &net.layers()[1];
        let col_norm = (0..l2.out_dim)
            .map(|j| {
                l2.weight[j * l2.in_dim..(j + 1) * l2.in_dim]
                    .iter()
                    .map(|&w| f64::from(w) * f64::from(w))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        Probe {
            inner: MlpSelector::new(net.clone(), n_hat, m_hat).unwrap(),
            net,
            col_norm,
            herders: vec![None; herders],
        }
    }
}

impl TargetSelector for Probe {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let (l1, l2) = (&self.net.layers()[0], &self.net.layers()[1]);
        let h: Vec<f64> = (0..l1.out_dim)
            .map(|o| {
                let s: f64 = (0..l1.in_dim)
                    .map(|i| f64::from(l1.weight[o * l1.in_dim + i]) * f64::from(view.obs[i]))
                    .sum::<f64>()
                    + f64::from(l1.bias[o]);
                s.max(0.0)
            })
            .collect();
        let z: Vec<f64> = (0..l2.out_dim)
            .map(|j| {
                (0..l2.in_dim)
                    .map(|i| f64::from(l2.weight[j * l2.in_dim + i]) * h[i])
                    .sum::<f64>()
                    + f64::from(l2.bias[j])
            })
            .collect();
        let mut c = COUNTS.lock().unwrap();
        c.forwards += 1;
        c.positive += z.iter().filter(|&&v| v > 0.0).count() as u64;
        let slot = &mut self.herders[view.herder];
        let mut need = vec![true; l2.out_dim];
        match slot {
            None => {
                *slot = Some(Track {
                    prev: h.clone(),
                    path: 0.0,
                    zref: z.clone(),
                    pref: vec![0.0; l2.out_dim],
                });
            }
            Some(Track {
                prev,
                path,
                zref,
                pref,
            }) => {
                let step: f64 = prev
                    .iter()
                    .zip(&h)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                *path += step;
                for j in 0..l2.out_dim {
                    let bound = zref[j] + self.col_norm[j] * (*path - pref[j]);
                    if bound < 0.0 {
                        need[j] = false;
                    } else {
                        zref[j] = z[j];
                        pref[j] = *path;
                    }
                }
                *prev = h;
            }
        }
        c.computed += need.iter().filter(|&&n| n).count() as u64;
        if c.per_output.is_empty() {
            c.per_output = vec![0; need.len()];
        }
        for (k, &n) in need.iter().enumerate() {
            c.per_output[k] += n as u64;
        }
        if !c.order.is_empty() {
            need = c.order.iter().map(|&k| need[k]).collect();
        }
        c.groups8 += need.chunks(8).filter(|g| g.iter().any(|&n| n)).count() as u64;
        c.blocks64 += need.chunks(64).filter(|g| g.iter().any(|&n| n)).count() as u64;
        drop(c);
        self.inner.select(view)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let episodes: u64 = args.get(1).map_or(Ok(20), |a| a.parse())?;
    let which = args.get(2).map_or("cooperative", |s| s.as_str());
    let net = match which {
        "cooperative" => pretrained::cooperative_network()?,
        "multiscale" => pretrained::multiscale_network()?,
        "large_scale" => pretrained::large_scale_network()?,
        "selection" => pretrained::selection_network()?,
        other => return Err(format!("unknown network {other}").into()),
    };
    let scenario = if which == "selection" { "1h5t" } else { "2h5t" };
    let cfg = Scenario::parse(scenario)?.config();
    let v = ValidationConfig {
        episodes,
        threads: 1,
        ..Default::default()
    };
    let drv = MlpDriver::new(pretrained::driving_network()?, cfg.model.v_max_h)?;
    // Pass 1 on validation seed 0 in the network's own output order; pass 2 on seed 1 with the
    // outputs ordered by how often pass 1 had to compute them.
    for pass in 0..2u64 {
        let v = ValidationConfig { seed: pass, ..v };
        let s = validate(
            &cfg,
            &v,
            |_| {
                (
                    Probe::new(net.clone(), cfg.n_hat, cfg.m_hat, cfg.herders),
                    drv.clone(),
                )
            },
            || {},
        )?;
        let mut c = COUNTS.lock().unwrap();
        let n = net.layers()[1].out_dim as f64 * c.forwards as f64;
        println!(
            "{scenario} {which}, {episodes} episodes, seed {pass}, success {:.3}: {} forwards; middle-layer outputs positive {:.1} %, left to compute by the bound {:.1} %, 8-output groups touched {:.1} %, 64-output blocks touched {:.1} % ({})",
            s.success_rate,
            c.forwards,
            100.0 * c.positive as f64 / n,
            100.0 * c.computed as f64 / n,
            100.0 * c.groups8 as f64 / (n / 8.0),
            100.0 * c.blocks64 as f64 / (n / 64.0),
            if pass == 0 {
                "network's order"
            } else {
                "ordered by pass 1's counts"
            },
        );
        let mut order: Vec<usize> = (0..c.per_output.len()).collect();
        order.sort_by_key(|&k| std::cmp::Reverse(c.per_output[k]));
        let always = c.per_output.iter().filter(|&&k| k * 2 > c.forwards).count();
        println!("  outputs computed in more than half the forwards: {always}");
        *c = Counts {
            order,
            ..Counts::default()
        };
    }
    Ok(())
}
