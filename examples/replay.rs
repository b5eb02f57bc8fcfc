//! Watch an episode: record one validation episode of any scenario and policy pair `validate`
//! accepts and write a self-contained HTML viewer and/or an animated GIF of it.
//!
//! ```text
//! cargo run --release --example replay -- --scenario 2h5t --episode 0 --html out/replay.html --gif out/replay.gif
//! cargo run --release --example replay -- --scenario 10h100t --pick first-failure --search 100 --html out/fail.html
//! cargo run --release --example replay -- --scenario 10h100t --driver heuristic --selector p2p --pick slowest-success --gif out/p2p.gif
//! ```
//!
//! - Policy and scenario flags are `validate`'s (`--scenario`, `--herders`, `--targets`, `--driver`,
//!   `--selector`, `--seed`, `--robust`, `--nw`, `--horizon`, `--ic`, `--ic-radius`, `--sensing`,
//!   `--sticky`, `--switch-margin`, `--target-order`); episode `i` is `validate`'s episode `i`
//!   (the stream `(seed, i)`), so the replay shows exactly the episode `validate` reported.
//! - `--episode N`, or `--pick first-failure|slowest-success` over episodes `0..--search`
//!   (run in parallel, as `validate` runs them).
//! - `--every K` (frames every K steps; default: at most `--max-frames` frames and about
//!   `--max-mb` MB of positions), `--size`, `--trail`, `--fps`, `--extent` for the viewer;
//!   `--gif-every`, `--gif-size`, `--gif-delay`, `--gif-trail` for the GIF.
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use shepherd_rl::env::plain_mlp::PlainMlp;
use shepherd_rl::env::{
    DrivingController, EnvConfig, FirstVisible, HysteresisSelector, MlpDriver, MlpSelector,
    Scenario, Sensing, Sticky, TargetOrder, TargetSelector, ValidationConfig, validate,
};
use shepherd_rl::policy::{LocalDrivingRule, SelectorKind};
use shepherd_rl::replay::{GifOptions, Replay, View, auto_extent, record_episode, write_gif};
use shepherd_rl::sim::{InitialCondition, RadiusLaw};

#[derive(Parser, Debug)]
#[command(about = "Record a shepherding episode as an HTML viewer and/or an animated GIF")]
struct Args {
    /// 1h1t, 1h5t, 2h5t or 10h100t.
    #[arg(long, default_value = "2h5t")]
    scenario: String,
    /// Override the number of herders.
    #[arg(long)]
    herders: Option<usize>,
    /// Override the number of targets.
    #[arg(long)]
    targets: Option<usize>,
    /// learned, heuristic, or a .safetensors file.
    #[arg(long, default_value = "learned")]
    driver: String,
    /// learned, independent, first, p2p, farthest, closest, voronoi, random, or a .safetensors file
    /// (default: first for 1h1t, learned otherwise).
    #[arg(long)]
    selector: Option<String>,
    /// Seed; episode i uses the stream (seed, i), as in validate.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The episode to record (ignored with --pick).
    #[arg(long, default_value_t = 0)]
    episode: u64,
    /// Pick the episode instead: first-failure or slowest-success among episodes 0..--search.
    #[arg(long)]
    pick: Option<String>,
    /// Episodes searched by --pick.
    #[arg(long, default_value_t = 100)]
    search: u64,
    /// Per-episode parameter perturbation, as validate --robust.
    #[arg(long, default_value_t = false)]
    robust: bool,
    /// Selection window n_w.
    #[arg(long, default_value_t = 1)]
    nw: u64,
    /// Override the horizon N_h.
    #[arg(long)]
    horizon: Option<u64>,
    /// Radius of the initial disc of herders and targets.
    #[arg(long)]
    ic_radius: Option<f64>,
    /// Initial positions: radius or area.
    #[arg(long, default_value = "radius")]
    ic: String,
    /// nearest or outside-goal.
    #[arg(long, default_value = "nearest")]
    sensing: String,
    /// Keep a sensed target outside the goal until it is in (not in the paper).
    #[arg(long, default_value_t = false)]
    sticky: bool,
    /// Learned selectors: hysteresis margin (not in the paper).
    #[arg(long)]
    switch_margin: Option<f64>,
    /// index or farthest-first.
    #[arg(long, default_value = "index")]
    target_order: String,
    /// Worker threads for --pick (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Write the HTML viewer here.
    #[arg(long)]
    html: Option<PathBuf>,
    /// Write the animated GIF here.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// A frame every this many steps (default: automatic, see --max-frames and --max-mb).
    #[arg(long)]
    every: Option<u64>,
    /// Automatic --every: at most this many frames.
    #[arg(long, default_value_t = 1500)]
    max_frames: u64,
    /// Automatic --every: at most about this many MB of embedded positions (4 bytes per agent
    /// per frame before base64).
    #[arg(long, default_value_t = 12.0)]
    max_mb: f64,
    /// Viewer canvas side in pixels.
    #[arg(long, default_value_t = 720)]
    size: u32,
    /// Half-width of the world shown (default: every recorded position in view).
    #[arg(long)]
    extent: Option<f64>,
    /// Trail length in frames (0: none).
    #[arg(long, default_value_t = 20)]
    trail: usize,
    /// Viewer frames per second at speed ×1.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// GIF: a frame every this many steps (a multiple of --every; default: about 120 frames).
    #[arg(long)]
    gif_every: Option<u64>,
    /// GIF side in pixels.
    #[arg(long, default_value_t = 400)]
    gif_size: u32,
    /// GIF frame delay in hundredths of a second.
    #[arg(long, default_value_t = 6)]
    gif_delay: u16,
    /// GIF herder trail length in GIF frames (0: none).
    #[arg(long, default_value_t = 8)]
    gif_trail: usize,
}

#[derive(Clone)]
enum Driver {
    Net(MlpDriver),
    Rule(LocalDrivingRule),
}

#[derive(Clone)]
enum Selector {
    Net(MlpSelector),
    First,
    Heuristic(SelectorKind),
}

fn load_net(path: &str) -> Result<PlainMlp> {
    PlainMlp::from_safetensors_file(path).with_context(|| format!("loading network '{path}'"))
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn config(args: &Args, scenario: Scenario) -> Result<EnvConfig> {
    let mut cfg = scenario.config();
    if let Some(n) = args.herders {
        cfg.herders = n;
        cfg.n_hat = cfg.n_hat.min(n.max(1));
    }
    if let Some(m) = args.targets {
        cfg.targets = m;
        cfg.m_hat = cfg.m_hat.min(m.max(1));
    }
    cfg.selection_window = args.nw;
    cfg.sensing = Sensing::parse(&args.sensing)?;
    cfg.target_order = TargetOrder::parse(&args.target_order)?;
    if let Some(h) = args.horizon {
        cfg.horizon = h;
    }
    let law = match args.ic.as_str() {
        "radius" => RadiusLaw::RadiusUniform,
        "area" => RadiusLaw::AreaUniform,
        other => bail!("unknown --ic '{other}' (radius or area)"),
    };
    for ic in [&mut cfg.herder_ic, &mut cfg.target_ic] {
        if let InitialCondition::Disc { law: l, .. } = ic {
            *l = law;
        }
    }
    if let Some(radius) = args.ic_radius {
        cfg.set_disc_radius(radius);
    }
    Ok(cfg)
}

fn run() -> Result<()> {
    let args = Args::parse();
    if args.html.is_none() && args.gif.is_none() {
        bail!("nothing to write: give --html PATH and/or --gif PATH");
    }
    for p in [&args.html, &args.gif].into_iter().flatten() {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty())
            && !dir.is_dir()
        {
            bail!(
                "cannot write {}: directory {} does not exist",
                p.display(),
                dir.display()
            );
        }
    }
    if args.switch_margin.is_some() && args.sticky {
        bail!("--switch-margin and --sticky are two commitment rules; choose one");
    }
    let scenario = Scenario::parse(&args.scenario)?;
    let mut cfg = config(&args, scenario)?;
    let v_max_h = cfg.model.v_max_h;
    let driver = match args.driver.as_str() {
        "heuristic" => Driver::Rule(LocalDrivingRule::for_lambda(5.0, cfg.model.lambda)?),
        "learned" => Driver::Net(MlpDriver::new(
            shepherd_rl::policy::pretrained::driving_network()?,
            v_max_h,
        )?),
        path => Driver::Net(MlpDriver::new(load_net(path)?, v_max_h)?),
    };
    let selector_name = args.selector.clone().unwrap_or_else(|| {
        if scenario == Scenario::Driving1h1t {
            "first"
        } else {
            "learned"
        }
        .to_string()
    });
    let net_selector = |mlp: PlainMlp, cfg: &mut EnvConfig| -> Result<Selector> {
        let m_hat = mlp.output_dim();
        let inputs = mlp.input_dim();
        if !inputs.is_multiple_of(2) || inputs / 2 <= m_hat {
            bail!(
                "a selection network needs 2(n̂ + m̂) inputs and m̂ outputs; got shape {:?}",
                mlp.shape()
            );
        }
        let n_hat = inputs / 2 - m_hat;
        if m_hat > cfg.targets || n_hat > cfg.herders {
            bail!(
                "the selection network senses m̂ = {m_hat} targets and n̂ = {n_hat} herders, but the scenario has m = {} and n = {}",
                cfg.targets,
                cfg.herders
            );
        }
        cfg.m_hat = m_hat;
        cfg.n_hat = n_hat;
        Ok(Selector::Net(MlpSelector::new(mlp, n_hat, m_hat)?))
    };
    let selector = match selector_name.as_str() {
        "first" => Selector::First,
        "learned" => {
            let net = if cfg.herders >= 2 {
                shepherd_rl::policy::pretrained::cooperative_network()?
            } else {
                shepherd_rl::policy::pretrained::selection_network()?
            };
            net_selector(net, &mut cfg)?
        }
        "independent" => net_selector(
            shepherd_rl::policy::pretrained::selection_network()?,
            &mut cfg,
        )?,
        name if name.ends_with(".safetensors") || std::path::Path::new(name).exists() => {
            net_selector(load_net(name)?, &mut cfg)?
        }
        name => Selector::Heuristic(SelectorKind::parse(name)?),
    };
    let hysteresis = match (&selector, args.switch_margin) {
        (Selector::Net(n), Some(margin)) => {
            let (n_hat, m_hat) = n.sizes();
            Some(HysteresisSelector::new(
                n.network().clone(),
                n_hat,
                m_hat,
                margin,
            )?)
        }
        (_, Some(_)) => bail!("--switch-margin needs a learned selector (a network)"),
        _ => None,
    };
    let seed = args.seed;
    let sticky = args.sticky;
    // Exactly validate's per-episode construction (heuristic selectors' RNG seeded per episode).
    let make = |i: u64| -> (Box<dyn TargetSelector>, Box<dyn DrivingController>) {
        let s: Box<dyn TargetSelector> = match (&selector, &hysteresis) {
            (_, Some(h)) => Box::new(h.clone()),
            (Selector::Net(n), None) => Box::new(n.clone()),
            (Selector::First, None) => Box::new(FirstVisible),
            (Selector::Heuristic(k), None) => k.build(seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        };
        let s: Box<dyn TargetSelector> = if sticky { Box::new(Sticky::new(s)) } else { s };
        let d: Box<dyn DrivingController> = match &driver {
            Driver::Net(n) => Box::new(n.clone()),
            Driver::Rule(r) => Box::new(*r),
        };
        (s, d)
    };
    let vcfg = ValidationConfig {
        episodes: args.search,
        seed,
        robust: args.robust.then_some(0.1),
        threads: args.threads,
        capture_every: None,
        capture_episodes: 0,
        ..ValidationConfig::default()
    };
    let episode = match args.pick.as_deref() {
        None => args.episode,
        Some(pick) => {
            let started = std::time::Instant::now();
            let summary = validate(&cfg, &vcfg, make, || {})?;
            let chosen = match pick {
                "first-failure" => summary.records.iter().find(|r| !r.success),
                "slowest-success" => summary
                    .records
                    .iter()
                    .filter(|r| r.success)
                    .max_by_key(|r| (r.settling_time, std::cmp::Reverse(r.episode))),
                other => bail!("unknown --pick '{other}' (first-failure or slowest-success)"),
            };
            let Some(r) = chosen else {
                bail!(
                    "no episode matches --pick {pick} among episodes 0..{} (success rate {:.1} %)",
                    args.search,
                    100.0 * summary.success_rate
                );
            };
            eprintln!(
                "picked episode {} ({pick}) of {} searched in {:.1} s",
                r.episode,
                args.search,
                started.elapsed().as_secs_f64()
            );
            r.episode
        }
    };
    // Automatic stride: record at the finest stride the memory/size budget allows over the
    // whole horizon, then keep at most --max-frames frames of the episode's actual length.
    let agents = (cfg.herders + cfg.targets) as f64;
    let round = |k: u64| {
        [
            1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 5000,
        ]
        .into_iter()
        .find(|&r| r >= k)
        .unwrap_or(k)
    };
    let base = match args.every {
        Some(0) => bail!("--every must be at least 1"),
        Some(k) => k,
        None => {
            let frames_by_size = (args.max_mb * 1e6 / (4.0 * agents)).floor().max(2.0) as u64;
            round(cfg.horizon.div_ceil(frames_by_size).max(1))
        }
    };
    let started = std::time::Instant::now();
    let (s, d) = make(episode);
    let mut rec = record_episode(&cfg, &vcfg, episode, s, d, base)?;
    if args.every.is_none() {
        let k = round(rec.record.steps.div_ceil(args.max_frames.max(1)).max(base));
        rec.decimate(k.div_ceil(base) * base);
    }
    let every = rec.every;
    let record_s = started.elapsed().as_secs_f64();
    let r = &rec.record;
    let title = format!(
        "{} n={} m={}: driver {}, selector {}{}, episode {} seed {}",
        scenario.name(),
        cfg.herders,
        cfg.targets,
        args.driver,
        selector_name,
        if args.sticky { " (sticky)" } else { "" },
        episode,
        seed
    );
    // Printed after the files are written: a reader that closes stdout early (`| head -1`,
    // SIGPIPE) cannot cost them.
    let mut lines = vec![format!(
        "{title}: {} in {} steps, tau* {}, CM {}, {} target switches; {} frames every {} steps (recorded in {:.1} s)",
        if r.success { "success" } else { "failure" },
        r.steps,
        r.settling_time.map_or("-".into(), |t| t.to_string()),
        r.cm.map_or("-".into(), |c| format!("{c:.3}")),
        r.target_switches,
        rec.steps.len(),
        every,
        record_s
    )];
    let extent = match args.extent {
        Some(e) if !(e.is_finite() && e > 0.0) => bail!("--extent must be positive, got {e}"),
        Some(e) => e,
        None => auto_extent(&rec),
    };
    if let Some(path) = &args.html {
        let mut replay = Replay::new(&rec);
        replay.view = View {
            extent,
            size: args.size,
        };
        replay.trail = args.trail;
        replay.fps = args.fps;
        replay.subtitle = std::env::args().collect::<Vec<_>>().join(" ");
        replay.write_html(path, &title)?;
        let bytes = std::fs::metadata(path)?.len();
        lines.push(format!(
            "wrote {} ({:.2} MB)",
            path.display(),
            bytes as f64 / 1e6
        ));
    }
    if let Some(path) = &args.gif {
        let gif_every = match args.gif_every {
            Some(k) => k,
            None => {
                let k = rec.record.steps.div_ceil(120).max(every);
                k.div_ceil(every) * every
            }
        };
        let started = std::time::Instant::now();
        let frames = write_gif(
            &rec,
            path,
            &GifOptions {
                view: View {
                    extent,
                    size: args.gif_size,
                },
                every: gif_every,
                delay_cs: args.gif_delay,
                trail: args.gif_trail,
            },
        )?;
        let bytes = std::fs::metadata(path)?.len();
        lines.push(format!(
            "wrote {} ({frames} frames every {gif_every} steps, {:.2} MB, {:.1} s)",
            path.display(),
            bytes as f64 / 1e6,
            started.elapsed().as_secs_f64()
        ));
    }
    for line in lines {
        println!("{line}");
    }
    Ok(())
}
