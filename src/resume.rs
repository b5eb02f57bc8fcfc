//! Resumable training: full checkpoints that survive a kill at any point, `--resume`, and a
//! graceful stop on SIGINT.
//!
//! A trainer calls [`Checkpoints::save`] at episode boundaries. Each checkpoint is a fresh
//! directory `<out>/resume/ep-<episodes done>/` holding the agent's full state
//! ([`DqnAgent::save_full`](crate::dqn::DqnAgent::save_full): weights, target network,
//! optimiser moments, counters, ε position, both RNG streams, replay buffer), the trainer's own
//! state as `state.json` (its arguments, episode index, evaluation history, best-so-far, …)
//! and any extra files (e.g. the best-so-far weights). Only when all of it is on disk is
//! `<out>/resume/latest` replaced (atomically) by the new directory's name, and then the older
//! directories are removed. So a process killed at any instant leaves `latest` naming a
//! complete checkpoint (or no `latest` at all, before the first one).
//!
//! Every environment episode of the trainers draws from the stream `(seed, episode)`, so the
//! episode index, the agent and the trainer state are all a resumed run needs to continue
//! exactly as the uninterrupted run would have: CI kills a short run with SIGKILL at a random
//! moment, resumes it, and compares the final weights byte for byte.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::dqn::DqnAgent;
use crate::dqn::checkpoint::write_atomic;

/// The checkpoint directory of a run, `<out>/resume/`.
#[derive(Debug, Clone)]
pub struct Checkpoints {
    dir: PathBuf,
}

/// What [`Checkpoints::load`] returns.
#[derive(Debug)]
pub struct Resumed<S> {
    /// The agent, exactly as saved.
    pub agent: DqnAgent,
    /// The trainer's state.
    pub state: S,
    /// The checkpoint's directory (for the extra files: [`Resumed::file`]).
    pub dir: PathBuf,
}

impl<S> Resumed<S> {
    /// The bytes of extra file `name` saved with the checkpoint, if it was saved.
    pub fn file(&self, name: &str) -> anyhow::Result<Option<Vec<u8>>> {
        let p = self.dir.join(name);
        if !p.exists() {
            return Ok(None);
        }
        Ok(Some(
            fs::read(&p).with_context(|| format!("reading {}", p.display()))?,
        ))
    }
}

const AGENT: &str = "agent";
const STATE: &str = "state.json";
const LATEST: &str = "latest";

fn sync_dir(dir: &Path) -> anyhow::Result<()> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing {}", dir.display()))
}

impl Checkpoints {
    /// The checkpoints of the run in `out`.
    pub fn of(out: &Path) -> Self {
        Checkpoints {
            dir: out.join("resume"),
        }
    }

    /// `<out>/resume/`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Saves a checkpoint taken after `episodes_done` episodes (see the module docs for the
    /// layout and why a kill at any point leaves a complete one).
    pub fn save<S: Serialize>(
        &self,
        episodes_done: u64,
        agent: &DqnAgent,
        state: &S,
        files: &[(&str, &[u8])],
    ) -> anyhow::Result<()> {
        let name = format!("ep-{episodes_done:09}");
        let dir = self.dir.join(&name);
        if dir.exists() {
            // A leftover of a run killed while writing it (`latest` never named it), or the
            // same point saved again: replace it whole.
            fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
        }
        fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        agent.save_full(dir.join(AGENT))?;
        write_atomic(&dir.join(STATE), &serde_json::to_vec_pretty(state)?)?;
        for (file, bytes) in files {
            write_atomic(&dir.join(file), bytes)?;
        }
        sync_dir(&dir)?;
        write_atomic(&self.dir.join(LATEST), name.as_bytes())?;
        sync_dir(&self.dir)?;
        for entry in fs::read_dir(&self.dir)? {
            let entry = entry?;
            let other = entry.file_name();
            let other = other.to_string_lossy();
            if other.starts_with("ep-") && other != name && entry.path().is_dir() {
                fs::remove_dir_all(entry.path())
                    .with_context(|| format!("removing {}", entry.path().display()))?;
            }
        }
        Ok(())
    }

    /// The directory `latest` names, if a checkpoint was completed.
    pub fn latest(&self) -> anyhow::Result<Option<PathBuf>> {
        let latest = self.dir.join(LATEST);
        if !latest.exists() {
            return Ok(None);
        }
        let name =
            fs::read_to_string(&latest).with_context(|| format!("reading {}", latest.display()))?;
        let name = name.trim();
        if !name.starts_with("ep-") || name.contains(['/', '\\']) {
            anyhow::bail!("{} names `{name}`, not a checkpoint", latest.display());
        }
        Ok(Some(self.dir.join(name)))
    }

    /// The trainer state of the latest checkpoint alone (e.g. to read the run's arguments
    /// before building anything).
    pub fn load_state<S: DeserializeOwned>(&self) -> anyhow::Result<S> {
        let dir = self.require_latest()?;
        let p = dir.join(STATE);
        let text = fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        serde_json::from_slice(&text).with_context(|| format!("parsing {}", p.display()))
    }

    /// The latest checkpoint: agent (with its replay buffer) and trainer state.
    pub fn load<S: DeserializeOwned>(&self) -> anyhow::Result<Resumed<S>> {
        let dir = self.require_latest()?;
        let agent = DqnAgent::load_full(dir.join(AGENT))
            .with_context(|| format!("loading the agent of {}", dir.display()))?;
        let state = self.load_state()?;
        Ok(Resumed { agent, state, dir })
    }

    fn require_latest(&self) -> anyhow::Result<PathBuf> {
        self.latest()?.ok_or_else(|| {
            anyhow::anyhow!(
                "{} holds no completed checkpoint (a run writes one every --checkpoint-every \
                 episodes and when it stops)",
                self.dir.display()
            )
        })
    }
}

/// Appends `line` and a newline to `file` in one write, so a killed process leaves whole
/// rows (or a last partial one that [`truncate_rows`] removes on resume).
pub fn append_line(file: &mut fs::File, line: &str) -> anyhow::Result<()> {
    let mut buf = String::with_capacity(line.len() + 1);
    buf.push_str(line);
    buf.push('\n');
    file.write_all(buf.as_bytes())?;
    Ok(())
}

/// Opens the CSV `path` of a resumed run for appending, keeping its header and its first
/// `rows` rows: the rows the checkpoint accounts for (later ones, written after it, belong to
/// episodes that run again). Fails when fewer than `rows` whole rows are there.
pub fn truncate_rows(path: &Path, rows: u64) -> anyhow::Result<fs::File> {
    let text = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut keep = 0usize;
    let mut lines = 0u64;
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' {
            lines += 1;
            keep = i + 1;
            if lines == rows + 1 {
                break;
            }
        }
    }
    if lines < rows + 1 {
        anyhow::bail!(
            "{} has {} whole rows, the checkpoint accounts for {rows}",
            path.display(),
            lines.saturating_sub(1)
        );
    }
    write_atomic(path, &text[..keep])?;
    Ok(fs::OpenOptions::new().append(true).open(path)?)
}

/// A flag raised by SIGINT (Ctrl-C): the trainers check it at episode boundaries and stop as
/// `--max-seconds` does (results, figures and a checkpoint written). A second SIGINT exits at
/// once with status 130.
#[derive(Debug, Clone)]
pub struct StopSignal(Arc<AtomicBool>);

impl StopSignal {
    /// Installs the SIGINT handler (once per process; later calls share the first flag).
    pub fn install() -> Self {
        static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
        let flag = FLAG
            .get_or_init(|| {
                let flag = Arc::new(AtomicBool::new(false));
                let seen = flag.clone();
                // If another handler is installed already, SIGINT keeps its behaviour.
                let _ = ctrlc::set_handler(move || {
                    if seen.swap(true, Ordering::SeqCst) {
                        std::process::exit(130);
                    }
                    eprintln!(
                        "\nSIGINT: stopping after this episode (results and a checkpoint are \
                         written; Ctrl-C again to exit at once)"
                    );
                });
                flag
            })
            .clone();
        StopSignal(flag)
    }

    /// A flag that nothing raises (library use without a handler).
    pub fn never() -> Self {
        StopSignal(Arc::new(AtomicBool::new(false)))
    }

    /// Raises the flag, as SIGINT does: a program (or a test) stops a trainer that it runs on
    /// another thread, which then ends as `--max-seconds` ends it.
    pub fn raise(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether SIGINT was received (or [`StopSignal::raise`] called).
    pub fn raised(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}
