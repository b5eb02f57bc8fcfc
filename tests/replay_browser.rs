//! The replay (issue 18): the recorded episode is validate's, the GIF's frames are the recorded
//! states, and the HTML viewer draws them — checked in headless Chromium by
//! `tests/replay/check_browser.py` (skipped when `/usr/bin/chromium` is missing unless
//! `REPLAY_REQUIRE_BROWSER=1`; install it with `scripts/install-chromium.sh`).
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use shepherd_rl::env::{
    MlpDriver, MlpSelector, Scenario, TargetSelector, ValidationConfig, validation_episode,
};
use shepherd_rl::policy::{LocalDrivingRule, SelectorKind, pretrained};
use shepherd_rl::replay::{
    GifOptions, Recording, Replay, View, auto_extent, browser_expectation, decode_gif, gif_frames,
    gif_index, radii, record_episode, write_gif,
};

fn out_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn learned(cfg: &mut shepherd_rl::env::EnvConfig) -> (MlpSelector, MlpDriver) {
    let net = pretrained::cooperative_network().unwrap();
    let m_hat = net.output_dim();
    let n_hat = net.input_dim() / 2 - m_hat;
    cfg.m_hat = m_hat;
    cfg.n_hat = n_hat;
    let driver = MlpDriver::new(pretrained::driving_network().unwrap(), cfg.model.v_max_h).unwrap();
    (MlpSelector::new(net, n_hat, m_hat).unwrap(), driver)
}

/// A 10h100t P2P episode, shortened: rich enough (100 targets, lines to distinct targets) and fast.
fn p2p_10h100t(horizon: u64, every: u64) -> Recording {
    p2p(10, 100, horizon, every)
}

/// A P2P + local-rule episode of the 10h100t scenario resized to `n` × `m`.
fn p2p(n: usize, m: usize, horizon: u64, every: u64) -> Recording {
    let mut cfg = Scenario::Large10h100t.config();
    cfg.herders = n;
    cfg.targets = m;
    cfg.horizon = horizon;
    let v = ValidationConfig {
        seed: 0,
        ..Default::default()
    };
    let i: u64 = 2;
    let sel = SelectorKind::parse("p2p")
        .unwrap()
        .build(i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let driver = LocalDrivingRule::for_lambda(5.0, cfg.model.lambda).unwrap();
    record_episode(&cfg, &v, i, sel, driver, every).unwrap()
}

#[test]
fn replay_is_validates_episode() {
    let mut cfg = Scenario::Cooperative2h5t.config();
    let (sel, driver) = learned(&mut cfg);
    let v = ValidationConfig {
        seed: 5,
        ..Default::default()
    };
    for i in [0u64, 3] {
        let rec = record_episode(&cfg, &v, i, sel.clone(), driver.clone(), 7).unwrap();
        let plain = validation_episode(&cfg, &v, i, sel.clone(), driver.clone()).unwrap();
        assert_eq!(
            rec.record, plain,
            "episode {i}: the replay's record is validate's"
        );
        // The running CM at the last frame is the episode's CM, computed the same way.
        assert_eq!(*rec.cm.last().unwrap(), plain.cm);
        assert_eq!(rec.cm[0], None);
        assert_eq!(*rec.steps.last().unwrap(), plain.steps);
        assert!(rec.steps.iter().all(|s| s % 7 == 0 || *s == plain.steps));
        let last = rec.targets.len() - 1;
        if plain.success {
            assert_eq!(rec.inside[last], cfg.targets);
        }
        assert!(
            rec.choices
                .iter()
                .all(|c| c.len() == 2 && c.iter().all(|t| t.is_some()))
        );
    }
    // Decimation keeps the same frames a coarser recording has.
    let mut fine = record_episode(&cfg, &v, 1, sel.clone(), driver.clone(), 5).unwrap();
    let coarse = record_episode(&cfg, &v, 1, sel, driver, 20).unwrap();
    fine.decimate(20);
    assert_eq!(fine, coarse);
}

#[test]
fn gif_frames_are_the_recorded_states() {
    let rec = p2p_10h100t(437, 10);
    let dir = out_dir("replay_gif");
    let path = dir.join("p2p.gif");
    let view = View {
        extent: auto_extent(&rec),
        size: 300,
    };
    let opts = GifOptions {
        view,
        every: 40,
        delay_cs: 5,
        trail: 4,
    };
    assert!(
        write_gif(&rec, &path, &GifOptions { every: 15, ..opts }).is_err(),
        "not a multiple of 10"
    );
    let written = write_gif(&rec, &path, &opts).unwrap();
    let expect = gif_frames(&rec, 40);
    // 437 steps: 0, 40, …, 400, then the last state (437).
    assert_eq!(expect.len(), 12);
    assert_eq!(written, 12);
    let (w, h, frames) = decode_gif(&path).unwrap();
    assert_eq!((w, h), (300, 300));
    assert_eq!(frames.len(), 12, "GIF frame count");
    let (hr, _) = radii(rec.n, rec.m);
    let hr_px = (hr * 300.0 / 560.0).max(2.0);
    for (g, f) in [(0usize, expect[0]), (11, *expect.last().unwrap())] {
        let img = &frames[g];
        let at = |p: [f64; 2]| {
            let q = view.to_pixel(p);
            img[q[1].floor() as usize * w + q[0].floor() as usize]
        };
        for p in &rec.herders[f] {
            assert_eq!(at(*p), gif_index::HERDER, "GIF frame {g}: herder at {p:?}");
        }
        let mut covered = 0;
        for p in &rec.targets[f] {
            let want = if p[0].hypot(p[1]) < rec.rho_g {
                gif_index::TARGET_IN
            } else {
                gif_index::TARGET_OUT
            };
            let got = at(*p);
            if got != want {
                let q = view.to_pixel(*p);
                let near = rec.herders[f].iter().any(|h| {
                    let r = view.to_pixel(*h);
                    (r[0] - q[0]).hypot(r[1] - q[1]) <= hr_px + 1.0
                });
                assert!(
                    near && got == gif_index::HERDER
                        || matches!(got, gif_index::TARGET_IN | gif_index::TARGET_OUT),
                    "GIF frame {g}: target at {p:?} drawn as {got}"
                );
                covered += 1;
            }
        }
        assert!(
            covered < rec.m / 10,
            "GIF frame {g}: {covered} targets covered"
        );
        // A corner far from everything is background.
        assert_eq!(img[(h - 2) * w + w - 2], gif_index::BACKGROUND);
    }
    // The first and last frames differ (the herd moved).
    assert_ne!(frames[0], frames[11]);
}

#[test]
fn html_viewer_in_headless_chromium() {
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    if !std::path::Path::new(&chromium).exists() {
        assert!(
            std::env::var("REPLAY_REQUIRE_BROWSER").is_err(),
            "REPLAY_REQUIRE_BROWSER is set but {chromium} is missing (scripts/install-chromium.sh)"
        );
        eprintln!("skipped: {chromium} not found (scripts/install-chromium.sh installs it)");
        return;
    }
    let dir = out_dir("replay_browser");
    // 10 × 100, and a crowd (the viewer writes > 2000 targets straight into the image).
    let mut cases = vec![
        ("p2p_10h100t", p2p_10h100t(600, 10)),
        ("p2p_20h2500t", p2p(20, 2500, 200, 2)),
    ];
    let mut cfg = Scenario::Cooperative2h5t.config();
    let (sel, driver) = learned(&mut cfg);
    let v = ValidationConfig {
        seed: 0,
        ..Default::default()
    };
    let sel: Box<dyn TargetSelector> = Box::new(sel);
    cases.push((
        "learned_2h5t",
        record_episode(&cfg, &v, 0, sel, driver, 4).unwrap(),
    ));
    for (name, rec) in &cases {
        let replay = Replay::new(rec);
        let html = dir.join(format!("{name}.html"));
        replay.write_html(&html, name).unwrap();
        let last = rec.steps.len() - 1;
        let frames = [0, last / 3, last];
        let expected = dir.join(format!("{name}.expected.json"));
        std::fs::write(
            &expected,
            browser_expectation(rec, &replay.view, &frames).to_string(),
        )
        .unwrap();
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/replay/check_browser.py");
        let started = Instant::now();
        let out = Command::new("python3")
            .args([script, html.to_str().unwrap(), expected.to_str().unwrap()])
            .env("CHROMIUM", &chromium)
            .output()
            .expect("python3 runs");
        let text = String::from_utf8_lossy(&out.stdout);
        eprintln!("{name}: {text}{}", String::from_utf8_lossy(&out.stderr));
        assert!(
            out.status.success(),
            "{name}: browser check failed after {:.1} s:\n{text}",
            started.elapsed().as_secs_f64()
        );
    }
}
