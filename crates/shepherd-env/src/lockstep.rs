//! Learned validation with many episodes advanced together ("lockstep"), so the selection
//! network runs once per step over every herder of every episode in flight, as one batched
//! forward ([`PlainMlp::argmax_batch_with`](plain_mlp::PlainMlp::argmax_batch_with)) instead
//! of one forward per herder, and so does the driving network.
//!
//! The result is **bit for bit [`validate`](crate::validate)'s** with
//! `(MlpSelector, MlpDriver)` on every episode: each episode keeps its own environment, random
//! stream and robustness draw ([`validation_episode`](crate::validation_episode)'s), the batched
//! forward gives every row exactly what the one-row forward gives, and the order in which
//! episodes share a batch changes nothing (tests/lockstep.rs).

use std::ops::Range;
use std::time::Instant;

use plain_mlp::BatchScratch;
use rayon::prelude::*;

use crate::config::EnvConfig;
use crate::controller::DrivingController;
use crate::error::EnvError;
use crate::learned::driving_observation;
use crate::learned::{MlpDriver, MlpSelector};
use crate::record::EpisodeRecord;
use crate::shepherding::ShepherdingEnv;
use crate::validation::{ValidationConfig, ValidationSummary, check_run, episode_env, on_threads};

/// How many episodes each worker keeps in flight by default: enough rows (× the herders) for
/// the selection network's weight blocks to be reused from cache, few enough that the
/// episodes' states stay in L2.
pub const DEFAULT_LANES: usize = 32;

/// [`validate`](crate::validate) with the learned pair `(selector, driver)` on every herder,
/// `lanes` episodes in flight per worker thread (see the module's documentation): the same
/// [`ValidationSummary`] (records, rates, τ*, CM) as
/// `validate(cfg, v, |_| (selector.clone(), driver.clone()), progress)` one episode at a time,
/// except its wall time (`validate` calls this for such a pair with `v.lanes`; here `lanes`
/// is given and `v.lanes` is not read). `lanes = 0` is an error naming the field.
///
/// ```
/// use shepherd_env::plain_mlp::PlainMlp;
/// use shepherd_env::{MlpDriver, MlpSelector, Scenario, ValidationConfig, validate, validate_lockstep};
/// let cfg = Scenario::Cooperative2h5t.config();
/// let sel = MlpSelector::new(PlainMlp::seeded_uniform(&[14, 32, 5], 1).unwrap(), 2, 5).unwrap();
/// let drv = MlpDriver::new(PlainMlp::seeded_uniform(&[6, 16, 25], 2).unwrap(), 5.0).unwrap();
/// let mut cfg = cfg;
/// cfg.horizon = 200;
/// let v = ValidationConfig { episodes: 6, seed: 3, threads: 1, ..Default::default() };
/// // `lanes: 0`: one episode at a time (with lanes > 0, `validate` itself runs this pair in
/// // lockstep).
/// let a = validate(&cfg, &ValidationConfig { lanes: 0, ..v }, |_| (sel.clone(), drv.clone()), || {}).unwrap();
/// let b = validate_lockstep(&cfg, &v, &sel, &drv, 4, || {}).unwrap();
/// assert_eq!(a.records, b.records);
/// ```
pub fn validate_lockstep<P: Fn() + Sync>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    selector: &MlpSelector,
    driver: &MlpDriver,
    lanes: usize,
    progress: P,
) -> Result<ValidationSummary, EnvError> {
    check_run(cfg, v)?;
    if lanes == 0 {
        return Err(crate::error::config("lanes", "must be at least 1"));
    }
    if selector.sizes() != (cfg.n_hat, cfg.m_hat) {
        return Err(EnvError::Network(format!(
            "the selection network is for (n̂, m̂) = {:?}, the scenario senses ({}, {})",
            selector.sizes(),
            cfg.n_hat,
            cfg.m_hat
        )));
    }
    let start = Instant::now();
    let threads = if v.threads == 0 {
        rayon::current_num_threads()
    } else {
        v.threads
    };
    // Contiguous shards, several per thread so that long episodes do not leave a thread idle;
    // each shard refills its lanes from its own indices.
    let shards = (threads * 4).max(1) as u64;
    let per = v.episodes.div_ceil(shards).max(1);
    let ranges: Vec<Range<u64>> = (0..v.episodes)
        .step_by(per as usize)
        .map(|a| a..(a + per).min(v.episodes))
        .collect();
    let run =
        |r: &Range<u64>| lockstep_episodes(cfg, v, selector, driver, r.clone(), lanes, &progress);
    let shards: Result<Vec<Vec<EpisodeRecord>>, EnvError> =
        on_threads(v.threads, || ranges.par_iter().map(run).collect())?;
    // Contiguous ranges in order, each sorted: the records in episode order.
    let records: Vec<EpisodeRecord> = shards?.into_iter().flatten().collect();
    Ok(ValidationSummary::from_records(
        records,
        start.elapsed().as_secs_f64(),
    ))
}

/// One episode in flight: its index, environment and current choices.
struct Lane {
    episode: u64,
    env: ShepherdingEnv<MlpDriver>,
    choices: Vec<Option<usize>>,
}

/// Episodes `range` of the validation run `v` (each [`validation_episode`](crate::validation_episode)'s
/// episode with the pair, the same record), up to `lanes` at a time on this thread, a lane
/// refilled as its episode ends; records in episode order, `progress` called as each
/// episode ends. For callers that shard episodes themselves (the herdability sweeps);
/// [`validate_lockstep`] checks the arguments first, this does not (an unchecked `lanes = 0`
/// runs nothing).
pub fn lockstep_episodes<P: Fn() + Sync>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    selector: &MlpSelector,
    driver: &MlpDriver,
    range: Range<u64>,
    lanes: usize,
    progress: &P,
) -> Result<Vec<EpisodeRecord>, EnvError> {
    let net = selector.network();
    let d = net.input_dim();
    let herders = cfg.herders;
    let mut records = Vec::with_capacity((range.end - range.start) as usize);
    let mut flight: Vec<Lane> = Vec::with_capacity(lanes);
    let mut next = range.start;
    let (mut rows, mut owners, mut slots) = (Vec::new(), Vec::new(), Vec::new());
    let mut scratch = BatchScratch::default();
    let mut controls = Vec::new();
    // The driving controller's own idle command for herders without a target.
    let mut idle = driver.clone();
    loop {
        while flight.len() < lanes && next < range.end {
            flight.push(Lane {
                episode: next,
                env: episode_env(cfg, v, next, driver.clone())?,
                choices: vec![None; herders],
            });
            next += 1;
        }
        if flight.is_empty() {
            break;
        }
        rows.clear();
        owners.clear();
        for (a, lane) in flight.iter_mut().enumerate() {
            if lane.env.selection_due() {
                lane.env.refresh_observations();
                for (j, obs) in lane.env.observations().iter().enumerate() {
                    debug_assert_eq!(obs.len(), d);
                    rows.extend_from_slice(obs);
                    owners.push((a, j));
                }
            }
        }
        if !owners.is_empty() {
            slots.resize(owners.len(), 0);
            net.argmax_batch_with(&rows, &mut slots, &mut scratch)
                .map_err(|e| EnvError::Network(e.to_string()))?;
            for (&(a, j), &slot) in owners.iter().zip(&slots) {
                let lane = &mut flight[a];
                lane.choices[j] = lane.env.visible_targets(j).get(slot).copied();
            }
        }
        // Driving: one row per herder with a target, in every episode in flight.
        rows.clear();
        for lane in &flight {
            let st = lane.env.state();
            for (j, c) in lane.choices.iter().enumerate() {
                if let Some(i) = *c {
                    let o = driving_observation(st.herders[j], st.targets[i], st.velocities[i]);
                    rows.extend_from_slice(&o);
                }
            }
        }
        slots.resize(rows.len() / 6, 0);
        driver
            .network()
            .argmax_batch_with(&rows, &mut slots, &mut scratch)
            .map_err(|e| EnvError::Network(e.to_string()))?;
        let mut actions = slots.iter();
        for lane in flight.iter_mut() {
            controls.clear();
            let params = *lane.env.params();
            for (j, c) in lane.choices.iter().enumerate() {
                let h = lane.env.state().herders[j];
                controls.push(match c {
                    Some(_) => driver.command_of(*actions.next().expect("one action per row")),
                    None => idle.idle(h, &params),
                });
            }
            lane.env.advance_with_controls(&lane.choices, &controls)?;
        }
        let mut a = 0;
        while a < flight.len() {
            if flight[a].env.is_done() {
                let mut done = flight.swap_remove(a);
                records.push(done.env.record(done.episode));
                progress();
            } else {
                a += 1;
            }
        }
    }
    records.sort_by_key(|r| r.episode);
    Ok(records)
}
