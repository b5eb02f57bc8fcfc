//! Watching an episode: record one validation episode with each herder's selected target, then
//! write it as a self-contained HTML viewer (canvas animation, no network) or an animated GIF.
//!
//! [`record_episode`] runs episode `i` of a validation run through
//! [`validation_episode`] itself — the same RNG stream `episode_rng(seed, i)`, the same robustness
//! draw — so a replay shows exactly the episode `validate` reported. A wrapper around the selector
//! logs every decision (so the herder → target lines and the running cooperative metric are the
//! ones the episode used); positions come from the environment's own trajectory capture, every
//! `every` steps plus the last state.
//!
//! ```
//! use shepherd_rl::env::{FirstVisible, Scenario, ValidationConfig};
//! use shepherd_rl::policy::LocalDrivingRule;
//! use shepherd_rl::replay::{Replay, record_episode};
//!
//! let mut cfg = Scenario::Cooperative2h5t.config();
//! cfg.horizon = 200;
//! let v = ValidationConfig { seed: 3, ..Default::default() };
//! let driver = LocalDrivingRule::for_lambda(5.0, cfg.model.lambda).unwrap();
//! let rec = record_episode(&cfg, &v, 0, FirstVisible, driver, 10).unwrap();
//! assert_eq!(rec.steps.first(), Some(&0));
//! assert_eq!(*rec.steps.last().unwrap(), rec.record.steps);
//! assert_eq!(rec.herders.len(), rec.steps.len());
//! assert!(rec.choices[0].iter().all(|c| c.is_some()));
//! let html = Replay::new(&rec).html("2h5t demo");
//! assert!(html.contains("window.replay") && !html.contains(" src="));
//! ```

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result, bail};
use base64::Engine;
use serde::Serialize;
use shepherd_env::{
    CooperationTracker, DrivingController, EnvConfig, EnvError, EpisodeRecord, HerderView,
    TargetSelector, ValidationConfig, validation_episode,
};

/// One recorded episode, decimated: frame `f` is the state after `steps[f]` steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Herders `n`.
    pub n: usize,
    /// Targets `m`.
    pub m: usize,
    /// Goal radius `ρ_G` (the goal is the disc of that radius at the origin).
    pub rho_g: f64,
    /// Decimation: a frame every this many steps (the last state is always a frame).
    pub every: u64,
    /// Step index of each frame.
    pub steps: Vec<u64>,
    /// Herder positions per frame.
    pub herders: Vec<Vec<[f64; 2]>>,
    /// Target positions per frame.
    pub targets: Vec<Vec<[f64; 2]>>,
    /// Per frame, each herder's selected target (global index) in force at that state: the
    /// decision taken at it, or for the last state the decision that led to it.
    pub choices: Vec<Vec<Option<usize>>>,
    /// Per frame, the targets inside the goal (`|T_i| < ρ_G`).
    pub inside: Vec<usize>,
    /// Per frame, the running cooperative metric `CM` over the steps so far (`None` before the
    /// first step and for one herder), computed as the environment does.
    pub cm: Vec<Option<f64>>,
    /// The episode's record (success, `τ*`, `CM`, steps), as validation reports it.
    pub record: EpisodeRecord,
    /// The validation seed.
    pub seed: u64,
}

/// Logs every `select_all` of the wrapped selector (one entry per decision, `n_w` steps apart).
struct LoggingSelector<'a, S> {
    inner: S,
    log: &'a mut Vec<Vec<Option<usize>>>,
}

impl<S: TargetSelector> TargetSelector for LoggingSelector<'_, S> {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        self.inner.select(view)
    }
    fn select_all(&mut self, views: &[HerderView<'_>], out: &mut [Option<usize>]) {
        self.inner.select_all(views, out);
        self.log.push(out.to_vec());
    }
}

/// Records episode `i` of the validation run `v` on `cfg` (the episode `validate` runs as its
/// `i`-th) with a frame every `every` steps (≥ 1) plus the last state.
pub fn record_episode<S: TargetSelector, D: DrivingController>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    i: u64,
    selector: S,
    driver: D,
    every: u64,
) -> Result<Recording, EnvError> {
    let every = every.max(1);
    let mut log = Vec::new();
    let vc = ValidationConfig {
        capture_every: Some(every),
        capture_episodes: i + 1,
        ..*v
    };
    let mut record = validation_episode(
        cfg,
        &vc,
        i,
        LoggingSelector {
            inner: selector,
            log: &mut log,
        },
        driver,
    )?;
    let traj = record
        .trajectory
        .take()
        .expect("validation_episode captures episode i when i < capture_episodes");
    let nw = cfg.selection_window.max(1);
    let decision = |k: u64| -> &Vec<Option<usize>> {
        let c = ((k / nw) as usize).min(log.len().saturating_sub(1));
        &log[c]
    };
    // The running CM exactly as the environment accumulates it: one observation per step of
    // the choices in force.
    let mut tracker = CooperationTracker::default();
    let mut cm = Vec::with_capacity(traj.steps.len());
    let mut k = 0u64;
    for &s in &traj.steps {
        while k < s {
            tracker.observe(decision(k));
            k += 1;
        }
        cm.push(tracker.value());
    }
    let rho_g = cfg.model.rho_g;
    let choices = traj.steps.iter().map(|&s| decision(s).clone()).collect();
    let inside = traj
        .targets
        .iter()
        .map(|f| f.iter().filter(|p| p[0].hypot(p[1]) < rho_g).count())
        .collect();
    Ok(Recording {
        n: cfg.herders,
        m: cfg.targets,
        rho_g,
        every,
        steps: traj.steps,
        herders: traj.herders,
        targets: traj.targets,
        choices,
        inside,
        cm,
        record,
        seed: v.seed,
    })
}

impl Recording {
    /// Keeps the frames at steps that are multiples of `every` (a multiple of `self.every`)
    /// and the last frame.
    ///
    /// # Panics
    /// If `every` is not a positive multiple of `self.every`.
    pub fn decimate(&mut self, every: u64) {
        assert!(
            every > 0 && every.is_multiple_of(self.every),
            "decimate({every}): not a multiple of {}",
            self.every
        );
        let keep: Vec<bool> = (0..self.steps.len())
            .map(|f| f + 1 == self.steps.len() || self.steps[f].is_multiple_of(every))
            .collect();
        fn filter<T>(v: &mut Vec<T>, keep: &[bool]) {
            let mut i = 0;
            v.retain(|_| {
                i += 1;
                keep[i - 1]
            });
        }
        filter(&mut self.steps, &keep);
        filter(&mut self.herders, &keep);
        filter(&mut self.targets, &keep);
        filter(&mut self.choices, &keep);
        filter(&mut self.inside, &keep);
        filter(&mut self.cm, &keep);
        self.every = every;
    }
}

/// The half-width of the square world view that holds every recorded position (at least
/// `1.2 ρ_G`), with a 4 % margin: positions are quantised on `[-extent, extent]`.
pub fn auto_extent(rec: &Recording) -> f64 {
    let mut r = rec.rho_g * 1.2;
    for f in rec.herders.iter().chain(&rec.targets) {
        for p in f {
            r = r.max(p[0].abs()).max(p[1].abs());
        }
    }
    r * 1.04
}

/// The view: a square of world half-width `extent` centred on the goal, drawn on `size` × `size`
/// pixels, `y` up. Shared by the HTML viewer, the GIF writer and the tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// World half-width.
    pub extent: f64,
    /// Canvas side in pixels.
    pub size: u32,
}

impl View {
    /// Pixel coordinates (continuous; pixel `(i, j)` covers `[i, i + 1) × [j, j + 1)`) of world
    /// point `p`.
    ///
    /// ```
    /// let v = shepherd_rl::replay::View { extent: 10.0, size: 200 };
    /// assert_eq!(v.to_pixel([0.0, 0.0]), [100.0, 100.0]);
    /// assert_eq!(v.to_pixel([-10.0, 10.0]), [0.0, 0.0]);
    /// ```
    pub fn to_pixel(&self, p: [f64; 2]) -> [f64; 2] {
        let s = self.size as f64 / (2.0 * self.extent);
        [(p[0] + self.extent) * s, (self.extent - p[1]) * s]
    }
}

/// Colours shared by the viewer and the GIF (RGB).
pub mod colors {
    /// Background.
    pub const BACKGROUND: [u8; 3] = [255, 255, 255];
    /// Goal disc fill.
    pub const GOAL_FILL: [u8; 3] = [226, 242, 226];
    /// Goal circle edge.
    pub const GOAL_EDGE: [u8; 3] = [90, 160, 90];
    /// A target outside the goal.
    pub const TARGET_OUT: [u8; 3] = [31, 119, 180];
    /// A target inside the goal.
    pub const TARGET_IN: [u8; 3] = [20, 120, 40];
    /// A herder.
    pub const HERDER: [u8; 3] = [214, 39, 40];
    /// A herder → selected target line.
    pub const LINE: [u8; 3] = [170, 170, 170];
    /// Trails.
    pub const TRAIL: [u8; 3] = [240, 180, 180];
    /// Text.
    pub const TEXT: [u8; 3] = [0, 0, 0];
}

/// Disc radii in pixels for `n` herders and `m` targets (smaller for crowds).
pub fn radii(n: usize, m: usize) -> (f64, f64) {
    let herder = if n <= 20 { 5.0 } else { 3.0 };
    let target = if m <= 50 {
        3.5
    } else if m <= 1000 {
        2.5
    } else {
        1.5
    };
    (herder, target)
}

/// Everything the HTML viewer embeds, with display options.
#[derive(Debug, Clone)]
pub struct Replay<'a> {
    /// The episode.
    pub rec: &'a Recording,
    /// The view (default: [`auto_extent`], 720 px).
    pub view: View,
    /// Trail length in frames (0: none; toggled with `t` in the viewer).
    pub trail: usize,
    /// Frames per second at speed ×1.
    pub fps: f64,
    /// A one-line description shown above the canvas (the command, the policy).
    pub subtitle: String,
}

#[derive(Serialize)]
struct Meta<'a> {
    title: &'a str,
    subtitle: &'a str,
    n: usize,
    m: usize,
    frames: usize,
    every: u64,
    rho_g: f64,
    extent: f64,
    size: u32,
    trail: usize,
    fps: f64,
    herder_radius: f64,
    target_radius: f64,
    colors: [[u8; 3]; 9],
    episode: u64,
    seed: u64,
    success: bool,
    settling_time: Option<u64>,
    cm: Option<f64>,
    steps: u64,
    /// Byte offsets of the arrays in the decoded data blob.
    layout: Layout,
}

#[derive(Serialize)]
struct Layout {
    positions: usize,
    choices: usize,
    steps: usize,
    inside: usize,
    cm: usize,
    total: usize,
}

/// Quantises `x ∈ [-extent, extent]` to 16 bits (clamped outside).
pub fn quantise(x: f64, extent: f64) -> u16 {
    (((x + extent) / (2.0 * extent)).clamp(0.0, 1.0) * 65535.0).round() as u16
}

impl<'a> Replay<'a> {
    /// Defaults: the whole episode in view, 720 px, 20-frame trails, 30 frames/s.
    pub fn new(rec: &'a Recording) -> Self {
        Replay {
            rec,
            view: View {
                extent: auto_extent(rec),
                size: 720,
            },
            trail: 20,
            fps: 30.0,
            subtitle: String::new(),
        }
    }

    /// The embedded binary blob: per frame `2(n + m)` u16 positions (herders then targets, x y
    /// interleaved, quantised on the view), then per frame `n` u32 choices (target + 1, 0 =
    /// none), then per frame u32 step, u32 targets inside, f32 running CM (NaN = none); all
    /// little-endian, each array 4-byte aligned.
    fn blob(&self) -> (Vec<u8>, Layout) {
        let rec = self.rec;
        let e = self.view.extent;
        let frames = rec.steps.len();
        let mut b = Vec::with_capacity(frames * (4 * (rec.n + rec.m) + 4 * rec.n + 12) + 8);
        for f in 0..frames {
            for p in rec.herders[f].iter().chain(&rec.targets[f]) {
                b.extend_from_slice(&quantise(p[0], e).to_le_bytes());
                b.extend_from_slice(&quantise(p[1], e).to_le_bytes());
            }
        }
        let choices = b.len(); // 4(n + m) bytes per frame: already 4-aligned
        for f in 0..frames {
            for c in &rec.choices[f] {
                b.extend_from_slice(&c.map_or(0u32, |t| t as u32 + 1).to_le_bytes());
            }
        }
        let steps = b.len();
        for &s in &rec.steps {
            b.extend_from_slice(&(s as u32).to_le_bytes());
        }
        let inside = b.len();
        for &c in &rec.inside {
            b.extend_from_slice(&(c as u32).to_le_bytes());
        }
        let cm = b.len();
        for c in &rec.cm {
            b.extend_from_slice(&c.map_or(f32::NAN, |v| v as f32).to_le_bytes());
        }
        let total = b.len();
        (
            b,
            Layout {
                positions: 0,
                choices,
                steps,
                inside,
                cm,
                total,
            },
        )
    }

    /// The self-contained HTML page (no network access: inline script and style, system fonts).
    pub fn html(&self, title: &str) -> String {
        let rec = self.rec;
        let (blob, layout) = self.blob();
        let (hr, tr) = radii(rec.n, rec.m);
        use colors::*;
        let meta = Meta {
            title,
            subtitle: &self.subtitle,
            n: rec.n,
            m: rec.m,
            frames: rec.steps.len(),
            every: rec.every,
            rho_g: rec.rho_g,
            extent: self.view.extent,
            size: self.view.size,
            trail: self.trail,
            fps: self.fps,
            herder_radius: hr,
            target_radius: tr,
            colors: [
                BACKGROUND, GOAL_FILL, GOAL_EDGE, TARGET_OUT, TARGET_IN, HERDER, LINE, TRAIL, TEXT,
            ],
            episode: rec.record.episode,
            seed: rec.seed,
            success: rec.record.success,
            settling_time: rec.record.settling_time,
            cm: rec.record.cm,
            steps: rec.record.steps,
            layout,
        };
        let meta = serde_json::to_string(&meta)
            .expect("the metadata serialises")
            .replace("</", "<\\/");
        let data = base64::engine::general_purpose::STANDARD.encode(&blob);
        HTML_TEMPLATE
            .replace("__TITLE__", &escape_html(title))
            .replace("__META__", &meta)
            .replace("__DATA__", &data)
    }

    /// Writes [`html`](Self::html) to `path`.
    pub fn write_html(&self, path: &Path, title: &str) -> Result<()> {
        crate::dqn::checkpoint::write_atomic(path, self.html(title).as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }
}

/// What a browser test expects the viewer to draw at the given frames: pixel positions of every
/// herder and target computed from the recorded (unquantised) state with `view`, whether each
/// target is inside the goal, and the colours and herder radius (JSON; read by
/// `tests/replay/check_browser.py`).
pub fn browser_expectation(rec: &Recording, view: &View, frames: &[usize]) -> serde_json::Value {
    let (hr, tr) = radii(rec.n, rec.m);
    let frames: Vec<serde_json::Value> = frames
        .iter()
        .map(|&f| {
            let herders: Vec<[f64; 2]> = rec.herders[f].iter().map(|p| view.to_pixel(*p)).collect();
            let targets: Vec<serde_json::Value> = rec.targets[f]
                .iter()
                .map(|p| {
                    let q = view.to_pixel(*p);
                    serde_json::json!([q[0], q[1], p[0].hypot(p[1]) < rec.rho_g])
                })
                .collect();
            serde_json::json!({
                "frame": f,
                "step": rec.steps[f],
                "herders": herders,
                "targets": targets,
            })
        })
        .collect();
    serde_json::json!({
        "size": view.size,
        "herder_rgb": colors::HERDER,
        "target_out_rgb": colors::TARGET_OUT,
        "target_in_rgb": colors::TARGET_IN,
        "background_rgb": colors::BACKGROUND,
        "herder_radius": hr,
        "target_radius": tr,
        "frames": frames,
    })
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// GIF options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GifOptions {
    /// The view (pixels and world extent).
    pub view: View,
    /// Use the recording's frames at steps that are multiples of this (plus the last frame);
    /// must be a multiple of the recording's `every`.
    pub every: u64,
    /// Delay between frames in hundredths of a second.
    pub delay_cs: u16,
    /// Herder trail length in GIF frames (0: none).
    pub trail: usize,
}

/// Palette indices of the GIF (the order of [`GIF_PALETTE`]).
pub mod gif_index {
    /// Background.
    pub const BACKGROUND: u8 = 0;
    /// Goal disc.
    pub const GOAL_FILL: u8 = 1;
    /// Goal edge.
    pub const GOAL_EDGE: u8 = 2;
    /// Target outside the goal.
    pub const TARGET_OUT: u8 = 3;
    /// Target inside the goal.
    pub const TARGET_IN: u8 = 4;
    /// Herder.
    pub const HERDER: u8 = 5;
    /// Herder → target line.
    pub const LINE: u8 = 6;
    /// Trail.
    pub const TRAIL: u8 = 7;
    /// Text.
    pub const TEXT: u8 = 8;
    /// Transparent (pixels unchanged since the previous frame).
    pub const TRANSPARENT: u8 = 9;
}

/// The GIF's global palette: [`colors`] in [`gif_index`] order, then the transparent slot and
/// padding to 16 entries.
pub const GIF_PALETTE: [[u8; 3]; 16] = {
    use colors::*;
    let mut p = [[0u8; 3]; 16];
    p[0] = BACKGROUND;
    p[1] = GOAL_FILL;
    p[2] = GOAL_EDGE;
    p[3] = TARGET_OUT;
    p[4] = TARGET_IN;
    p[5] = HERDER;
    p[6] = LINE;
    p[7] = TRAIL;
    p[8] = TEXT;
    p[9] = [255, 0, 255];
    p
};

/// The recording's frame indices a GIF with stride `every` shows: steps that are multiples of
/// `every`, and the last frame.
pub fn gif_frames(rec: &Recording, every: u64) -> Vec<usize> {
    let last = rec.steps.len() - 1;
    (0..=last)
        .filter(|&f| f == last || rec.steps[f].is_multiple_of(every.max(1)))
        .collect()
}

/// A raster of palette indices.
struct Raster {
    w: usize,
    px: Vec<u8>,
}

impl Raster {
    fn set(&mut self, x: i64, y: i64, c: u8) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.w {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }
    /// Pixels whose centres lie within `r` of `(cx, cy)`.
    fn disc(&mut self, cx: f64, cy: f64, r: f64, c: u8) {
        let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
        let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.set(x, y, c);
                }
            }
        }
    }
    fn line(&mut self, a: [f64; 2], b: [f64; 2], c: u8) {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = (len * 2.0).ceil().max(1.0) as usize;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let x = a[0] + t * (b[0] - a[0]);
            let y = a[1] + t * (b[1] - a[1]);
            self.set(x.floor() as i64, y.floor() as i64, c);
        }
    }
    /// Digits and a few letters in a 3 × 5 font, scaled by `s`, from `(x, y)` (top left).
    fn text(&mut self, x: i64, y: i64, s: i64, text: &str, c: u8) {
        let mut cx = x;
        for ch in text.chars() {
            let rows: [u8; 5] = match ch {
                '0' => [7, 5, 5, 5, 7],
                '1' => [2, 6, 2, 2, 7],
                '2' => [7, 1, 7, 4, 7],
                '3' => [7, 1, 7, 1, 7],
                '4' => [5, 5, 7, 1, 1],
                '5' => [7, 4, 7, 1, 7],
                '6' => [7, 4, 7, 5, 7],
                '7' => [7, 1, 1, 1, 1],
                '8' => [7, 5, 7, 5, 7],
                '9' => [7, 5, 7, 1, 7],
                'k' => [4, 5, 6, 5, 5],
                'i' => [2, 0, 2, 2, 2],
                'n' => [0, 6, 5, 5, 5],
                '=' => [0, 7, 0, 7, 0],
                '/' => [1, 1, 2, 4, 4],
                _ => [0; 5],
            };
            for (r, bits) in rows.iter().enumerate() {
                for b in 0..3 {
                    if bits >> (2 - b) & 1 == 1 {
                        for dy in 0..s {
                            for dx in 0..s {
                                self.set(cx + b * s + dx, y + r as i64 * s + dy, c);
                            }
                        }
                    }
                }
            }
            cx += 4 * s;
        }
    }
}

/// Draws frame `f` of `rec` (with herder trails over the frames `trail_frames`) as palette
/// indices, row-major, `size²` pixels: goal, trails, herder → target lines, targets, herders,
/// then the step counter and targets inside at the top left.
pub fn render_frame(rec: &Recording, view: &View, f: usize, trail_frames: &[usize]) -> Vec<u8> {
    use gif_index::*;
    let w = view.size as usize;
    let mut r = Raster {
        w,
        px: vec![BACKGROUND; w * w],
    };
    let scale = view.size as f64 / (2.0 * view.extent);
    let c = view.to_pixel([0.0, 0.0]);
    let rg = rec.rho_g * scale;
    r.disc(c[0], c[1], rg, GOAL_FILL);
    let steps = (rg * 8.0).ceil().max(16.0) as usize;
    for i in 0..steps {
        let a0 = i as f64 / steps as f64 * std::f64::consts::TAU;
        let a1 = (i + 1) as f64 / steps as f64 * std::f64::consts::TAU;
        r.line(
            [c[0] + rg * a0.cos(), c[1] + rg * a0.sin()],
            [c[0] + rg * a1.cos(), c[1] + rg * a1.sin()],
            GOAL_EDGE,
        );
    }
    for j in 0..rec.n {
        for w2 in trail_frames.windows(2) {
            r.line(
                view.to_pixel(rec.herders[w2[0]][j]),
                view.to_pixel(rec.herders[w2[1]][j]),
                TRAIL,
            );
        }
    }
    for (j, ch) in rec.choices[f].iter().enumerate() {
        if let Some(t) = *ch {
            r.line(
                view.to_pixel(rec.herders[f][j]),
                view.to_pixel(rec.targets[f][t]),
                LINE,
            );
        }
    }
    let (hr, tr) = radii(rec.n, rec.m);
    // The GIF is smaller than the viewer: scale the discs less than the canvas.
    let k = view.size as f64 / 560.0;
    let (hr, tr) = ((hr * k).max(2.0), (tr * k).max(1.0));
    for p in &rec.targets[f] {
        let q = view.to_pixel(*p);
        let col = if p[0].hypot(p[1]) < rec.rho_g {
            TARGET_IN
        } else {
            TARGET_OUT
        };
        r.disc(q[0], q[1], tr, col);
    }
    for p in &rec.herders[f] {
        let q = view.to_pixel(*p);
        r.disc(q[0], q[1], hr, HERDER);
    }
    let s = if view.size >= 400 { 2 } else { 1 };
    r.text(
        4,
        4,
        s,
        &format!("k={} in={}/{}", rec.steps[f], rec.inside[f], rec.m),
        TEXT,
    );
    r.px
}

/// Writes an animated GIF of `rec` (frames of [`gif_frames`], looping; each frame after the
/// first stores only the rectangle that changed, unchanged pixels transparent). Returns the
/// number of frames.
pub fn write_gif(rec: &Recording, path: &Path, opts: &GifOptions) -> Result<usize> {
    if opts.every == 0 || !opts.every.is_multiple_of(rec.every) {
        bail!(
            "the GIF stride {} must be a positive multiple of the recording's every ({})",
            opts.every,
            rec.every
        );
    }
    if opts.view.size < 16 || opts.view.size > 4096 {
        bail!(
            "GIF size {} must be within 16..=4096 pixels",
            opts.view.size
        );
    }
    let frames = gif_frames(rec, opts.every);
    let size = opts.view.size as u16;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let palette: Vec<u8> = GIF_PALETTE.iter().flatten().copied().collect();
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), size, size, &palette)?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let w = size as usize;
    let mut prev: Option<Vec<u8>> = None;
    for (g, &f) in frames.iter().enumerate() {
        let trail = &frames[g.saturating_sub(opts.trail)..=g];
        let cur = render_frame(rec, &opts.view, f, trail);
        let delay = if g + 1 == frames.len() {
            opts.delay_cs.saturating_mul(20).max(100)
        } else {
            opts.delay_cs
        };
        let mut frame = match &prev {
            None => gif::Frame {
                width: size,
                height: size,
                buffer: std::borrow::Cow::Borrowed(&cur),
                ..Default::default()
            },
            Some(p) => {
                // The bounding box of the changed pixels (at least one pixel).
                let (mut x0, mut y0, mut x1, mut y1) = (w, w, 0, 0);
                for y in 0..w {
                    for x in 0..w {
                        if cur[y * w + x] != p[y * w + x] {
                            x0 = x0.min(x);
                            x1 = x1.max(x);
                            y0 = y0.min(y);
                            y1 = y1.max(y);
                        }
                    }
                }
                if x0 > x1 {
                    (x0, y0, x1, y1) = (0, 0, 0, 0);
                }
                let mut buf = Vec::with_capacity((x1 - x0 + 1) * (y1 - y0 + 1));
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let i = y * w + x;
                        buf.push(if cur[i] == p[i] {
                            gif_index::TRANSPARENT
                        } else {
                            cur[i]
                        });
                    }
                }
                gif::Frame {
                    left: x0 as u16,
                    top: y0 as u16,
                    width: (x1 - x0 + 1) as u16,
                    height: (y1 - y0 + 1) as u16,
                    transparent: Some(gif_index::TRANSPARENT),
                    buffer: std::borrow::Cow::Owned(buf),
                    ..Default::default()
                }
            }
        };
        frame.delay = delay;
        frame.dispose = gif::DisposalMethod::Keep;
        enc.write_frame(&frame)?;
        prev = Some(cur);
    }
    enc.into_inner()?.flush()?;
    Ok(frames.len())
}

/// Decodes a GIF written by [`write_gif`] (or any GIF whose frames all keep the previous
/// picture) into full palette-index frames, compositing each frame over the last.
pub fn decode_gif(path: &Path) -> Result<(usize, usize, Vec<Vec<u8>>)> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(std::io::BufReader::new(file))?;
    let (w, h) = (dec.width() as usize, dec.height() as usize);
    let mut canvas = vec![0u8; w * h];
    let mut out = Vec::new();
    while let Some(fr) = dec.read_next_frame()? {
        for y in 0..fr.height as usize {
            for x in 0..fr.width as usize {
                let v = fr.buffer[y * fr.width as usize + x];
                if Some(v) != fr.transparent {
                    canvas[(fr.top as usize + y) * w + fr.left as usize + x] = v;
                }
            }
        }
        out.push(canvas.clone());
    }
    Ok((w, h, out))
}

const HTML_TEMPLATE: &str = r##"<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>__TITLE__</title>
<style>
  body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 12px; color: #222; background: #fafafa; }
  h1 { font-size: 17px; margin: 0 0 2px 0; }
  #subtitle { font-size: 12px; color: #666; margin-bottom: 6px; font-family: monospace; }
  #wrap { display: flex; gap: 14px; align-items: flex-start; flex-wrap: wrap; }
  canvas { border: 1px solid #ccc; background: #fff; display: block; }
  #panel { font-size: 13px; min-width: 250px; max-width: 330px; }
  #panel table td { padding: 1px 6px 1px 0; }
  #panel .v { font-family: monospace; font-weight: bold; }
  #controls { margin: 8px 0; display: flex; gap: 6px; align-items: center; flex-wrap: wrap; }
  #scrub { width: 100%; }
  .keys { color: #666; font-size: 12px; line-height: 1.5; }
  kbd { border: 1px solid #bbb; border-radius: 3px; padding: 0 3px; background: #fff; font-size: 11px; }
</style>
</head>
<body>
<h1 id="title">__TITLE__</h1>
<div id="subtitle"></div>
<div id="wrap">
  <div>
    <canvas id="view"></canvas>
    <input id="scrub" type="range" min="0" max="0" value="0" step="1" aria-label="frame">
  </div>
  <div id="panel">
    <div id="controls">
      <button id="play" type="button">Play</button>
      <label>speed <select id="speed">
        <option value="0.25">×0.25</option><option value="0.5">×0.5</option>
        <option value="1" selected>×1</option><option value="2">×2</option>
        <option value="4">×4</option><option value="8">×8</option><option value="16">×16</option>
      </select></label>
      <label><input id="trails" type="checkbox" checked> trails</label>
      <label><input id="lines" type="checkbox" checked> targets chosen</label>
    </div>
    <table>
      <tr><td>step</td><td class="v" id="step">0</td></tr>
      <tr><td>frame</td><td class="v" id="frame">0</td></tr>
      <tr><td>targets inside</td><td class="v" id="inside">0</td></tr>
      <tr><td>CM so far</td><td class="v" id="cm">–</td></tr>
      <tr><td>episode</td><td class="v" id="episode"></td></tr>
      <tr><td>outcome</td><td class="v" id="outcome"></td></tr>
    </table>
    <p class="keys"><kbd>Space</kbd> play/pause · <kbd>←</kbd>/<kbd>→</kbd> one frame
      (<kbd>Shift</kbd>: 10) · <kbd>Home</kbd>/<kbd>End</kbd> first/last ·
      <kbd>+</kbd>/<kbd>−</kbd> speed · <kbd>t</kbd> trails · <kbd>l</kbd> lines</p>
    <p class="keys">Red: herders; blue: targets outside the goal, green: inside; grey line:
      each herder's selected target; green disc: the goal region.</p>
  </div>
</div>
<script id="replay-meta" type="application/json">__META__</script>
<script id="replay-data" type="application/octet-stream">__DATA__</script>
<script>
"use strict";
(function () {
  const meta = JSON.parse(document.getElementById("replay-meta").textContent);
  const raw = atob(document.getElementById("replay-data").textContent.trim());
  const bytes = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  if (bytes.length !== meta.layout.total) throw new Error("replay data: " + bytes.length + " bytes, expected " + meta.layout.total);
  const buf = bytes.buffer, L = meta.layout, F = meta.frames, n = meta.n, m = meta.m;
  const pos = new Uint16Array(buf, L.positions, F * 2 * (n + m));
  const choices = new Uint32Array(buf, L.choices, F * n);
  const steps = new Uint32Array(buf, L.steps, F);
  const inside = new Uint32Array(buf, L.inside, F);
  const cms = new Float32Array(buf, L.cm, F);
  const S = meta.size, E = meta.extent, scale = S / (2 * E);
  const rgb = (c) => "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")";
  const C = meta.colors.map(rgb);
  const [BG, GOAL_FILL, GOAL_EDGE, T_OUT, T_IN, HERDER, LINE, TRAIL] = C;
  const canvas = document.getElementById("view");
  canvas.width = S; canvas.height = S;
  canvas.style.width = S + "px"; canvas.style.height = S + "px";
  const ctx = canvas.getContext("2d", { alpha: false, willReadFrequently: m > 2000 });
  const $ = (id) => document.getElementById(id);
  const scrub = $("scrub"), playBtn = $("play"), speedSel = $("speed");
  scrub.max = String(F - 1);
  $("subtitle").textContent = meta.subtitle;
  $("episode").textContent = meta.episode + " (seed " + meta.seed + ")";
  $("outcome").textContent = (meta.success ? "success, τ* " + meta.settling_time : "failure") +
    ", " + meta.steps + " steps" + (meta.cm === null ? "" : ", CM " + meta.cm.toFixed(3));
  // World coordinate (dequantised) -> pixel; x right, y up.
  const wx = (q) => (q / 65535) * 2 * E - E;
  const px = (q) => (wx(q) + E) * scale;
  const py = (q) => (E - wx(q)) * scale;
  let frame = 0, playing = false, speed = 1, acc = 0, last = null, drawCount = 0;
  let trails = meta.trail > 0, lines = true;
  $("trails").checked = trails;
  let drawn = { herders: [], targets: [], lines: [] };
  const base = (f) => f * 2 * (n + m);
  function draw() {
    const f = frame, b = base(f), rho2 = meta.rho_g * meta.rho_g;
    ctx.fillStyle = BG; ctx.fillRect(0, 0, S, S);
    ctx.beginPath(); ctx.arc(E * scale, E * scale, meta.rho_g * scale, 0, 2 * Math.PI);
    ctx.fillStyle = GOAL_FILL; ctx.fill(); ctx.lineWidth = 1.5; ctx.strokeStyle = GOAL_EDGE; ctx.stroke();
    if (trails && meta.trail > 0 && f > 0) {
      const f0 = Math.max(0, f - meta.trail);
      ctx.lineWidth = 1.5; ctx.strokeStyle = TRAIL;
      for (let k = f0; k < f; k++) {
        ctx.globalAlpha = 0.15 + 0.85 * (k - f0 + 1) / (f - f0);
        ctx.beginPath();
        const b0 = base(k), b1 = base(k + 1);
        for (let j = 0; j < n; j++) {
          ctx.moveTo(px(pos[b0 + 2 * j]), py(pos[b0 + 2 * j + 1]));
          ctx.lineTo(px(pos[b1 + 2 * j]), py(pos[b1 + 2 * j + 1]));
        }
        if (m <= 200) {
          for (let i = n; i < n + m; i++) {
            ctx.moveTo(px(pos[b0 + 2 * i]), py(pos[b0 + 2 * i + 1]));
            ctx.lineTo(px(pos[b1 + 2 * i]), py(pos[b1 + 2 * i + 1]));
          }
        }
        ctx.stroke();
      }
      ctx.globalAlpha = 1;
    }
    const H = new Array(n), T = new Array(m), Ls = [];
    for (let j = 0; j < n; j++) H[j] = [px(pos[b + 2 * j]), py(pos[b + 2 * j + 1])];
    for (let i = 0; i < m; i++) T[i] = [px(pos[b + 2 * (n + i)]), py(pos[b + 2 * (n + i) + 1])];
    if (lines) {
      ctx.beginPath(); ctx.lineWidth = 1; ctx.strokeStyle = LINE;
      for (let j = 0; j < n; j++) {
        const c = choices[f * n + j];
        if (c > 0) {
          const t = T[c - 1];
          ctx.moveTo(H[j][0], H[j][1]); ctx.lineTo(t[0], t[1]);
          Ls.push([H[j][0], H[j][1], t[0], t[1]]);
        }
      }
      ctx.stroke();
    }
    const tr = meta.target_radius, big = m > 2000;
    if (big) {
      // Crowds: write the targets' pixels straight into the image (a square of side 2·tr).
      const img = ctx.getImageData(0, 0, S, S), px32 = new Uint32Array(img.data.buffer);
      const abgr = (c) => (255 << 24 | c[2] << 16 | c[1] << 8 | c[0]) >>> 0;
      const cin = abgr(meta.colors[4]), cout = abgr(meta.colors[3]), h = Math.round(tr);
      for (let i = 0; i < m; i++) {
        const x = wx(pos[b + 2 * (n + i)]), y = wx(pos[b + 2 * (n + i) + 1]);
        const c = x * x + y * y < rho2 ? cin : cout, p = T[i];
        const x0 = Math.max(0, Math.round(p[0] - tr)), x1 = Math.min(S, Math.round(p[0] - tr) + 2 * h);
        const y0 = Math.max(0, Math.round(p[1] - tr)), y1 = Math.min(S, Math.round(p[1] - tr) + 2 * h);
        for (let yy = y0; yy < y1; yy++) for (let xx = x0; xx < x1; xx++) px32[yy * S + xx] = c;
      }
      ctx.putImageData(img, 0, 0);
    } else {
      for (const inGoal of [false, true]) {
        ctx.beginPath();
        for (let i = 0; i < m; i++) {
          const x = wx(pos[b + 2 * (n + i)]), y = wx(pos[b + 2 * (n + i) + 1]);
          if ((x * x + y * y < rho2) !== inGoal) continue;
          const p = T[i];
          ctx.moveTo(p[0] + tr, p[1]); ctx.arc(p[0], p[1], tr, 0, 2 * Math.PI);
        }
        ctx.fillStyle = inGoal ? T_IN : T_OUT; ctx.fill();
      }
    }
    ctx.beginPath();
    const hr = meta.herder_radius;
    for (let j = 0; j < n; j++) { ctx.moveTo(H[j][0] + hr, H[j][1]); ctx.arc(H[j][0], H[j][1], hr, 0, 2 * Math.PI); }
    ctx.fillStyle = HERDER; ctx.fill();
    drawn = { herders: H, targets: T, lines: Ls };
    drawCount++;
    $("step").textContent = steps[f] + " / " + steps[F - 1];
    $("frame").textContent = f + " / " + (F - 1);
    $("inside").textContent = inside[f] + " / " + m;
    $("cm").textContent = isNaN(cms[f]) ? "–" : cms[f].toFixed(3);
    scrub.value = String(f);
  }
  function seek(f) { frame = Math.max(0, Math.min(F - 1, Math.round(f))); draw(); }
  function setPlaying(p) {
    playing = p && F > 1;
    if (playing && frame >= F - 1) seek(0);
    playBtn.textContent = playing ? "Pause" : "Play";
    last = null; acc = 0;
  }
  function tick(t) {
    if (playing) {
      if (last !== null) {
        acc += (t - last) / 1000 * meta.fps * speed;
        const k = Math.floor(acc);
        if (k > 0) {
          acc -= k;
          if (frame + k >= F - 1) { seek(F - 1); setPlaying(false); } else seek(frame + k);
        }
      }
      last = t;
    }
    requestAnimationFrame(tick);
  }
  function setSpeed(s) { speed = s; speedSel.value = String(s); }
  const speeds = [0.25, 0.5, 1, 2, 4, 8, 16];
  playBtn.addEventListener("click", () => setPlaying(!playing));
  scrub.addEventListener("input", () => { seek(Number(scrub.value)); });
  speedSel.addEventListener("change", () => setSpeed(Number(speedSel.value)));
  $("trails").addEventListener("change", (e) => { trails = e.target.checked; draw(); });
  $("lines").addEventListener("change", (e) => { lines = e.target.checked; draw(); });
  document.addEventListener("keydown", (e) => {
    if (e.target && e.target.tagName === "SELECT") return;
    const step = e.shiftKey ? 10 : 1;
    let used = true;
    switch (e.key) {
      case " ": setPlaying(!playing); break;
      case "ArrowRight": setPlaying(false); seek(frame + step); break;
      case "ArrowLeft": setPlaying(false); seek(frame - step); break;
      case "Home": seek(0); break;
      case "End": seek(F - 1); break;
      case "+": case "=": setSpeed(speeds[Math.min(speeds.length - 1, speeds.indexOf(speed) + 1)]); break;
      case "-": case "_": setSpeed(speeds[Math.max(0, speeds.indexOf(speed) - 1)]); break;
      case "t": $("trails").checked = trails = !trails; draw(); break;
      case "l": $("lines").checked = lines = !lines; draw(); break;
      default: used = false;
    }
    if (used) e.preventDefault();
  });
  // A small API for tests and the console.
  window.replay = {
    meta: meta,
    frames: F,
    frame: () => frame,
    step: () => steps[frame],
    steps: () => Array.from(steps),
    seek: seek,
    play: () => setPlaying(true),
    pause: () => setPlaying(false),
    playing: () => playing,
    drawCount: () => drawCount,
    drawnPositions: () => drawn,
    canvasRect: () => { const r = canvas.getBoundingClientRect(); return { x: r.left + canvas.clientLeft, y: r.top + canvas.clientTop, width: canvas.clientWidth, height: canvas.clientHeight }; },
  };
  seek(0);
  requestAnimationFrame(tick);
  document.body.dataset.ready = "1";
})();
</script>
</body>
</html>
"##;
