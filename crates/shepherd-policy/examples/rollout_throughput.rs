//! Learned-rollout throughput with the shipped networks, one thread, by wall clock **and by
//! on-CPU time** of the process (`/proc/self/stat`'s user + system time, 10 ms ticks: the
//! work runs on a rayon worker), so a busy machine does not hide a change:
//! the same episodes one at a time (`validate`) and in lockstep (`validate_lockstep`, one
//! batched forward per network per step), their records compared, alternating `--repeats`
//! times so both see the same machine.
//!
//! `cargo run --release -p shepherd-policy --example rollout_throughput -- --scenario 2h5t --episodes 64`
//! (also `--lanes N`, `--repeats N`, `--horizon N`, `--mode one-at-a-time|lockstep|both`)
use std::time::Instant;

use shepherd_env::plain_mlp::Isa;
use shepherd_env::{
    MlpDriver, MlpSelector, Scenario, ValidationConfig, validate, validate_lockstep,
};
use shepherd_policy::pretrained;

/// Nanoseconds of user + system CPU time of this process (Linux, at the usual 100 ticks/s).
fn cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(ticks * 10_000_000)
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().unwrap_or_else(|_| panic!("bad value for {name}")))
        .unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scenario: String = arg(&args, "--scenario", "2h5t".to_string());
    let episodes: u64 = arg(&args, "--episodes", 64);
    let lanes: usize = arg(&args, "--lanes", 32);
    let repeats: usize = arg(&args, "--repeats", 3);
    let horizon: u64 = arg(&args, "--horizon", 0);
    // `both` (default), or only `one-at-a-time` / `lockstep` (for a profiler).
    let only: String = arg(&args, "--mode", "both".to_string());
    let mut cfg = Scenario::parse(&scenario)?.config();
    if horizon > 0 {
        cfg.horizon = horizon;
    }
    let v = ValidationConfig {
        episodes,
        seed: 0,
        threads: 1,
        lanes: 0, // `validate` one episode at a time; lockstep is asked for explicitly below
        ..Default::default()
    };
    let isa = Isa::detected();
    let sel = MlpSelector::new(pretrained::cooperative_network()?, cfg.n_hat, cfg.m_hat)?;
    let drv = MlpDriver::new(pretrained::driving_network()?, cfg.model.v_max_h)?;
    println!("{scenario}, {episodes} episodes, seed 0, one thread, {isa:?}, lanes {lanes}");
    let mut reference = None;
    for rep in 0..repeats {
        for mode in ["one-at-a-time", "lockstep"] {
            if only != "both" && only != mode {
                continue;
            }
            let (t0, c0) = (Instant::now(), cpu_ns());
            let s = if mode == "lockstep" {
                validate_lockstep(&cfg, &v, &sel, &drv, lanes, || {})?
            } else {
                validate(&cfg, &v, |_| (sel.clone(), drv.clone()), || {})?
            };
            let wall = t0.elapsed().as_secs_f64();
            let cpu = c0.zip(cpu_ns()).map(|(a, b)| (b - a) as f64 * 1e-9);
            let steps: u64 = s.records.iter().map(|r| r.steps).sum();
            match &reference {
                None => reference = Some(s.records.clone()),
                Some(r) => assert_eq!(r, &s.records, "{mode} changed an episode"),
            }
            println!(
                "run {rep} {mode:>13}: {steps} episode-steps, {:.3e}/s wall, {}/s on-CPU",
                steps as f64 / wall,
                cpu.map_or("-".into(), |c| format!("{:.3e}", steps as f64 / c))
            );
        }
    }
    Ok(())
}
