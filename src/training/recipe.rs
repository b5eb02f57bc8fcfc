//! `train_all`: a whole training recipe, from random initialisation, as one call.
//!
//! [`shipped`] is the recipe of the shipped networks, [`paper`] the paper's own. Each is a
//! plain list of stages, each a trainer's (or the averager's) command line (for [`shipped`]
//! exactly as docs/REPRODUCTION.md §3 gives it), with the paths between stages filled in. [`run`] runs the stages in dependency order, two at a time where they are
//! independent (`jobs`), each into `<out>/<stage>/`, and writes `<out>/report.json` (each
//! stage's command, seed, wall time and selected checkpoint) and the validation Table of the
//! three networks it made. `resume` skips finished stages (`<out>/<stage>/stage.json`) and
//! resumes an interrupted trainer stage from its own checkpoint, so a killed `train_all` loses
//! at most a few episodes.

use std::collections::{BTreeMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use clap::Parser;
use serde::{Deserialize, Serialize};

use super::average::{AverageArgs, average_networks};
use super::driving::{DrivingArgs, resume_driving, train_driving};
use super::keep::EvalKeep;
use super::select::{SelectDriverArgs, select_driver};
use super::table::{TableRowArgs, table_row};
use super::{ResumeOptions, SelectionArgs, load_driver, resume_selection, train_selection_until};
use crate::dqn::checkpoint::write_atomic;
use crate::resume::{Checkpoints, StopSignal};

/// What one stage runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Task {
    /// `train_driving` with these arguments.
    Driving(Box<DrivingArgs>),
    /// `train_selection` / `train_cooperative` with these arguments.
    Selection(Box<SelectionArgs>),
    /// `average_networks` with these arguments.
    Average(AverageArgs),
    /// `select_driver` with these arguments.
    Select(SelectDriverArgs),
    /// One row of the validation Table (`validate`; see [`super::table`]).
    Table(Box<TableRowArgs>),
}

/// One stage of a recipe.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stage {
    /// Its name, also its directory under the recipe's output.
    pub name: String,
    /// The stages whose outputs it reads.
    pub needs: Vec<String>,
    /// The equivalent command line (for the report and for a reader).
    pub command: String,
    /// What it runs.
    pub task: Task,
}

/// How big a recipe is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Size {
    /// The shipped recipe.
    Full,
    /// Every stage a few short episodes (CI: checks the plumbing, not the networks).
    Quick,
}

fn stage(
    name: &str,
    needs: &[&str],
    program: &str,
    flags: Vec<String>,
    out: &Path,
) -> anyhow::Result<Stage> {
    let dir = out.join(name);
    let mut argv = vec![program.to_string()];
    argv.extend(flags);
    let task = match program {
        "train_driving" => {
            argv.extend(["--out".into(), dir.display().to_string()]);
            let args = DrivingArgs::try_parse_from(&argv)?;
            // Checked now, so that a flag no agent can take fails before any stage runs.
            args.dqn_config()
                .and(args.initial_half_widths())
                .and(args.env_config())
                .with_context(|| format!("stage {name} ({program})"))?;
            Task::Driving(Box::new(args))
        }
        "train_selection" | "train_cooperative" => {
            if program == "train_cooperative" {
                // The `train_cooperative` binary's defaults, unless the recipe gives its own.
                let has = |flag: &str| argv.iter().any(|a| a == flag);
                let mut defaults = Vec::new();
                for (flag, value) in [("--herders", "2"), ("--name", "cooperative")] {
                    if !has(flag) {
                        defaults.extend([flag.to_string(), value.to_string()]);
                    }
                }
                argv.splice(1..1, defaults);
            }
            argv.extend(["--out".into(), dir.display().to_string()]);
            let args = SelectionArgs::try_parse_from(&argv)?;
            args.dqn_config()
                .and(args.env_config())
                .with_context(|| format!("stage {name} ({program})"))?;
            Task::Selection(Box::new(args))
        }
        "average_networks" => Task::Average(AverageArgs::try_parse_from(&argv)?),
        "select_driver" => Task::Select(SelectDriverArgs::try_parse_from(&argv)?),
        other => anyhow::bail!("unknown program {other}"),
    };
    Ok(Stage {
        name: name.into(),
        needs: needs.iter().map(|s| s.to_string()).collect(),
        command: argv.join(" "),
        task,
    })
}

fn flags(s: &str) -> Vec<String> {
    s.split_whitespace().map(String::from).collect()
}

/// The recipes write their stages' command lines as text and split them on whitespace
/// ([`flags`]), so a path in them must have none: checked for `what` (a flag's name) before
/// any stage is made, instead of a stage failing on a path cut in two.
fn no_whitespace(what: &str, path: &Path) -> anyhow::Result<()> {
    let text = path.display().to_string();
    if text.is_empty() || text.contains(char::is_whitespace) {
        anyhow::bail!(
            "{what} '{text}': the recipe's command lines are split on whitespace, so the path \
             must be non-empty and have none"
        );
    }
    Ok(())
}

/// Flags passed on to a recipe's trainer stages, after the recipe's own (so they override
/// them): how `train_all --sigma 0.8 --targets 4` retrains everything for another model.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Passthrough {
    /// To every trainer stage (the model's flags, e.g. `--sigma 0.8`).
    pub all: Vec<String>,
    /// To the selection trainers only (e.g. `--targets 4`: the 1h5t and 2h5t networks become
    /// 1h4t and 2h4t ones; the driving network always has one target).
    pub selection: Vec<String>,
}

/// Under which driving network the shipped recipe trains its selection network and the first
/// two cooperative stages (base and shaped); the cooperative fine-tunes always use the chosen
/// driver.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum SelectionDriver {
    /// Driving stage 2's network, as in the shipped networks' chain: those stages start
    /// beside the driver's refinement, but learn under a weaker driver than the one the Table
    /// validates (from scratch at the paper's λ the 2h5t network then misses 100 % on seed 0
    /// by one episode; at λ = 1.5 the 1h5t network reaches only 82.9–85.7 %).
    Stage2,
    /// The recipe's final driver (`driving`, chosen after the refinement), the default since
    /// session 23: those stages wait for it and learn under the driver that the Table
    /// validates. From scratch it meets every Table goal on seeds 0–2 at the paper's model,
    /// in less wall time, because a better driver ends training episodes sooner
    /// (docs/REPRODUCTION.md §3, session 23).
    #[default]
    Chosen,
}

/// How long the shipped recipe's upper stages train (`train_all --recipe shipped` or
/// `--recipe fast`). The driving chain, the cooperative base and shaped stages and every
/// seed are the same in both; each training run is deterministic and its ε falls per
/// decision, not per episode, so a shorter stage is the first episodes of the longer one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum Length {
    /// As docs/REPRODUCTION.md §3 gives it: the selection stage 15,000 episodes, the two
    /// cooperative fine-tunes 3000 each, the cooperative network the mean of 33 checkpoints.
    #[default]
    Full,
    /// The selection stage 10,000 episodes (so it ends about when the shaped stage does) and
    /// the two fine-tunes 2000 each (then side by side, one core each), the cooperative
    /// network the mean of 23 checkpoints (the shaped stage's 11 and episodes 1000-2000 of
    /// each fine-tune); the shaped stage and the fine-tunes keep those checkpoints without
    /// evaluating them (`--eval-every 0 --save-every 200`: the same bytes; nothing downstream
    /// reads those evaluations). From scratch at the paper's model it met every Table goal
    /// (docs/REPRODUCTION.md §3, session 34).
    Fast,
}

/// Options of the shipped recipe beyond its size and the flags passed on. `Default` is
/// `train_all`'s recipe; the shipped networks' chain trained its selection stages as
/// `selection_driver: SelectionDriver::Stage2` does.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ShippedOptions {
    /// The driver of the selection and first cooperative stages.
    pub selection_driver: SelectionDriver,
    /// How long the selection stage and the cooperative fine-tunes train.
    #[serde(default)]
    pub length: Length,
    /// Polish rounds of the driver (`train_all --driving-polish K`; 0, the default, is the
    /// recipe as it was, the same stages and bytes). With `K > 0` the driver that
    /// `select_driver` chooses from the refinement's two means (then `driving-first`) is
    /// refined `K` more times, each run the refinement's command from that driver with
    /// training seed `0, 1, …, K − 1` (`driving-polish-<k>`, side by side, one core each), each
    /// averaged over its checkpoints of episodes 100–300 (`driving-polish-<k>-mean`), and the
    /// recipe's driver is whichever of `driving-first` and those `K` means fails least in
    /// 10,000 1h1t episodes (`driving`). Not in the shipped chain: at λ = 1.5 the first driver
    /// fails in 63 of 10,000 episodes and misses the 1h1t goal, where one such run's mean
    /// failed in 1 (docs/REPRODUCTION.md §3, session 36); the means of separate runs differ
    /// much more than their episodes' noise, so the rounds are a search and the 10,000
    /// episodes pick.
    #[serde(default)]
    pub driving_polish: u32,
}

/// The most polish rounds [`ShippedOptions::driving_polish`] takes.
pub const MAX_DRIVING_POLISH: u32 = 64;

/// The recipe of the three shipped networks (docs/REPRODUCTION.md §3) with the default
/// [`ShippedOptions`] (the selection stages under the chosen driver; the shipped networks'
/// chain trained them as [`SelectionDriver::Stage2`] does: [`shipped_with`]), into `out`;
/// `extra` is passed on to its trainer stages.
pub fn shipped(out: &Path, size: Size, extra: &Passthrough) -> anyhow::Result<Vec<Stage>> {
    shipped_with(out, size, extra, &ShippedOptions::default())
}

/// [`shipped`] with `options` (the default options give the same stages).
pub fn shipped_with(
    out: &Path,
    size: Size,
    extra: &Passthrough,
    options: &ShippedOptions,
) -> anyhow::Result<Vec<Stage>> {
    no_whitespace("--out", out)?;
    if options.driving_polish > MAX_DRIVING_POLISH {
        anyhow::bail!(
            "driving_polish (--driving-polish) {}: at most {MAX_DRIVING_POLISH} rounds (each is \
             a 300-episode training run)",
            options.driving_polish
        );
    }
    let p = |stage: &str, file: &str| out.join(stage).join(file).display().to_string();
    // The driver of the selection, cooperative-base and cooperative-shaped stages.
    let sd = match options.selection_driver {
        SelectionDriver::Stage2 => "driving-2",
        SelectionDriver::Chosen => "driving",
    };
    let quick = size == Size::Quick;
    // (episodes, evaluation every, checkpoints averaged) of the stages whose length matters.
    let n = |full: u64, quick_n: u64| if quick { quick_n } else { full };
    // The stages that `Length::Fast` shortens: (full, fast, quick) episodes.
    let fast = options.length == Length::Fast;
    let len = |full: u64, fast_n: u64, quick_n: u64| n(if fast { fast_n } else { full }, quick_n);
    let (selection_episodes, fine_tune_episodes) = (len(15_000, 10_000, 4), len(3000, 2000, 4));
    // How the shaped stage and the fine-tunes keep the checkpoints that the means average:
    // the shipped recipe evaluates them (every 200 episodes, 100 episodes each) and keeps every
    // evaluated network; nothing downstream reads those evaluations (the fine-tunes start from
    // a checkpoint and a mean, the cooperative network is a mean), so the fast recipe keeps
    // the same networks without evaluating them (`--save-every`, the same bytes).
    let keep_checkpoints = if fast {
        format!("--eval-every 0 --save-every {}", n(200, 2))
    } else {
        "--save-every-eval".to_string()
    };
    let shrink_driving = if quick {
        " --horizon 300 --learning-starts 100 --eval-every 2 --eval-episodes 2"
    } else {
        ""
    };
    let shrink_selection = if quick {
        " --horizon 600 --nw 20 --learning-starts 20 --eval-every 2 --eval-episodes 2"
    } else {
        ""
    };
    let soup = |stage: &str, first: u64, last: u64, step: u64| -> Vec<String> {
        (first..=last)
            .step_by(step as usize)
            .map(|e| p(stage, &format!("cooperative-ep{e}.safetensors")))
            .collect()
    };
    let driving_trainer = |f: String, shrink: &str| -> Vec<String> {
        let mut v = flags(&(f + shrink));
        v.extend(extra.all.iter().cloned());
        v
    };
    let selection_trainer = |f: String, shrink: &str| -> Vec<String> {
        let mut v = flags(&(f + shrink));
        v.extend(extra.all.iter().chain(&extra.selection).cloned());
        v
    };
    let coop_flags = "--double-dqn --buffer-size 100000 --loss huber --reward-scale 0.001 \
                      --eval-episodes 100";
    let (aa_first, aa_step) = (n(2000, 2), n(200, 2));
    let (ae_first, ae_step) = (n(1000, 2), n(200, 2));
    // The refinement's checkpoints (one every 10 episodes) in the two candidate means:
    // episodes 100-300 (21) and 150-300 (16).
    let (refine_episodes, dr_mid, dr_late, dr_step) = (n(300, 4), n(100, 2), n(150, 4), n(10, 2));
    let ckpts = |stage: &str, first: u64| -> Vec<String> {
        (first..=refine_episodes)
            .step_by(dr_step as usize)
            .map(|e| p(stage, &format!("driving-ep{e}.safetensors")))
            .collect()
    };
    let refine_ckpts = |first: u64| ckpts("driving-refine", first);
    // The refinement's command from `init` (the polish rounds run it too, one core each).
    let refine_flags = |seed: u64, init: String, threads: u8| -> Vec<String> {
        driving_trainer(
            format!(
                "--seed {seed} --init {init} --exploration-rate 0.03 --learning-rate 5e-5 \
                 --ic-half-widths 50,100 --horizon 4000 --per-quadrant 0 --buffer-size 100000 \
                 --eval-episodes 1000 --eval-every 10 --save-every-eval --eval-threads {threads} \
                 --step-threads {threads} --episodes {refine_episodes}"
            ),
            shrink_driving,
        )
    };
    let polish = options.driving_polish;
    // With polish rounds, the first choice is `driving-first` and `driving` the last.
    let first_choice = if polish > 0 {
        "driving-first"
    } else {
        "driving"
    };
    let select = |name: &str, needs: &[&str], candidates: Vec<String>| -> anyhow::Result<Stage> {
        stage(
            name,
            needs,
            "select_driver",
            [
                flags(&format!("--episodes {}", n(10_000, 20))),
                extra.all.clone(),
                vec!["--out".into(), p(name, "driving.safetensors")],
                candidates,
            ]
            .concat(),
            out,
        )
    };
    let mut stages = vec![
        // Driving (nothing runs beside this chain, so its greedy evaluations and its gradient
        // steps take both cores: the same results as one): stage 1 from random initialisation, stage 2 on a wider
        // domain, a refinement that keeps a network every 10 episodes, two means of its
        // checkpoints (episodes 100-300 and 150-300), and of those the one with fewer failures in 10,000
        // 1h1t episodes: far fewer failures, on two training trajectories, than the earlier
        // mean of stage 2 and the refinement's best (docs/REPRODUCTION.md §3, session 16).
        stage(
            "driving-1",
            &[],
            "train_driving",
            driving_trainer(
                format!(
                    "--seed 0 --episodes {} --buffer-size 100000 --eval-threads 2 --step-threads 2",
                    n(4000, 4)
                ),
                shrink_driving,
            ),
            out,
        )?,
        stage(
            "driving-2",
            &["driving-1"],
            "train_driving",
            driving_trainer(
                format!(
                    "--seed 0 --init {} --ic-half-widths 50,100 --horizon 4000 --per-quadrant 0 \
                     --buffer-size 100000 --eval-episodes 300 --eval-p2p-episodes {} --eval-threads 2 \
                     --step-threads 2 --episodes {}",
                    p("driving-1", "driving.safetensors"),
                    n(100, 1),
                    n(600, 4)
                ),
                shrink_driving,
            ),
            out,
        )?,
        stage(
            "driving-refine",
            &["driving-2"],
            "train_driving",
            refine_flags(0, p("driving-2", "driving.safetensors"), 2),
            out,
        )?,
        stage(
            "driving-mid",
            &["driving-refine"],
            "average_networks",
            [
                vec!["--out".into(), p("driving-mid", "driving.safetensors")],
                refine_ckpts(dr_mid),
            ]
            .concat(),
            out,
        )?,
        stage(
            "driving-late",
            &["driving-refine"],
            "average_networks",
            [
                vec!["--out".into(), p("driving-late", "driving.safetensors")],
                refine_ckpts(dr_late),
            ]
            .concat(),
            out,
        )?,
        select(
            first_choice,
            &["driving-mid", "driving-late"],
            vec![
                p("driving-mid", "driving.safetensors"),
                p("driving-late", "driving.safetensors"),
            ],
        )?,
        // The 1h5t selection network, with the chosen driver (or stage 2's: `options`). The recipe's longest stage: its
        // greedy evaluations take both cores (the same results as one), so it gains on the
        // cooperative chain beside it, which has time to spare. 15,000 episodes (the paper's E
        // and the shipped chain's run: 20,000): that run's best evaluation was at episode
        // 14,600 (runs/all-3 to all-6), and ε falls per decision, so its first 15,000 episodes
        // are the same run and give the same network (docs/REPRODUCTION.md §3, session 19).
        stage(
            "selection",
            &[sd],
            "train_selection",
            selection_trainer(
                format!(
                    "--seed 0 --driver {} {coop_flags} --eval-threads 2 --episodes {}",
                    p(sd, "driving.safetensors"),
                    selection_episodes
                ),
                shrink_selection,
            ),
            out,
        )?,
        // The cooperative network: a base run, a shaped fine-tune, two fine-tunes with the
        // averaged driver, and the mean of 33 of their checkpoints. The base run's best
        // evaluation was at episode 3600 of the 10,000 that the shipped network's chain ran
        // (runs/all-3 to all-5), and ε falls per decision, not per episode, so its first
        // 4000 episodes are the same run and give the same network (docs/REPRODUCTION.md §3,
        // session 17).
        stage(
            "cooperative-base",
            &[sd],
            "train_cooperative",
            selection_trainer(
                format!(
                    "--seed 1 --driver {} {coop_flags} --episodes {}",
                    p(sd, "driving.safetensors"),
                    n(4000, 4)
                ),
                shrink_selection,
            ),
            out,
        )?,
        stage(
            "cooperative-shaped",
            &["cooperative-base", sd],
            "train_cooperative",
            selection_trainer(
                format!(
                    "--seed 1 --init {} --driver {} {coop_flags} --same-target-penalty 40 \
                     {keep_checkpoints} --episodes {}",
                    p("cooperative-base", "cooperative.safetensors"),
                    p(sd, "driving.safetensors"),
                    n(4000, 4)
                ),
                shrink_selection,
            ),
            out,
        )?,
    ];
    if polish > 0 {
        // The polish rounds (`ShippedOptions::driving_polish`), after the first choice and
        // before the stages that read `driving`.
        let at = stages
            .iter()
            .position(|st| st.name == first_choice)
            .map_or(stages.len(), |i| i + 1);
        let mut rounds = Vec::new();
        let mut candidates = vec![p(first_choice, "driving.safetensors")];
        let mut means = Vec::new();
        for k in 1..=u64::from(polish) {
            let run = format!("driving-polish-{k}");
            let mean = format!("{run}-mean");
            rounds.push(stage(
                &run,
                &[first_choice],
                "train_driving",
                refine_flags(k - 1, p(first_choice, "driving.safetensors"), 1),
                out,
            )?);
            rounds.push(stage(
                &mean,
                &[run.as_str()],
                "average_networks",
                [
                    vec!["--out".into(), p(&mean, "driving.safetensors")],
                    ckpts(&run, dr_mid),
                ]
                .concat(),
                out,
            )?);
            candidates.push(p(&mean, "driving.safetensors"));
            means.push(mean);
        }
        let needs: Vec<&str> = std::iter::once(first_choice)
            .chain(means.iter().map(String::as_str))
            .collect();
        rounds.push(select("driving", &needs, candidates)?);
        stages.splice(at..at, rounds);
    }
    stages.push(stage(
        "cooperative-shaped-soup",
        &["cooperative-shaped"],
        "average_networks",
        [
            vec![
                "--out".into(),
                p("cooperative-shaped-soup", "cooperative.safetensors"),
            ],
            soup("cooperative-shaped", aa_first, n(4000, 4), aa_step),
        ]
        .concat(),
        out,
    )?);
    stages.push(stage(
        "cooperative-ft1",
        &["cooperative-shaped", "driving"],
        "train_cooperative",
        selection_trainer(
            format!(
                "--seed 1 --init {} --driver {} {coop_flags} --same-target-penalty 40 \
                 {keep_checkpoints} --episodes {}",
                p(
                    "cooperative-shaped",
                    &format!("cooperative-ep{}.safetensors", n(2800, 4))
                ),
                p("driving", "driving.safetensors"),
                fine_tune_episodes
            ),
            shrink_selection,
        ),
        out,
    )?);
    stages.push(stage(
        "cooperative-ft2",
        &["cooperative-shaped-soup", "driving"],
        "train_cooperative",
        selection_trainer(
            format!(
                "--seed 2 --init {} --driver {} {coop_flags} --same-target-penalty 40 \
                 {keep_checkpoints} --episodes {}",
                p("cooperative-shaped-soup", "cooperative.safetensors"),
                p("driving", "driving.safetensors"),
                fine_tune_episodes
            ),
            shrink_selection,
        ),
        out,
    )?);
    stages.push(stage(
        "cooperative",
        &["cooperative-shaped", "cooperative-ft1", "cooperative-ft2"],
        "average_networks",
        [
            vec![
                "--out".into(),
                p("cooperative", "cooperative.safetensors"),
                "--lineage".into(),
                [
                    p("cooperative-base", "run.json"),
                    p("cooperative-shaped-soup", "cooperative.json"),
                    p("driving", "driving.json"),
                ]
                .join(","),
            ],
            soup("cooperative-shaped", aa_first, n(4000, 4), aa_step),
            soup("cooperative-ft1", ae_first, fine_tune_episodes, ae_step),
            soup("cooperative-ft2", ae_first, fine_tune_episodes, ae_step),
        ]
        .concat(),
        out,
    )?);
    Ok(stages)
}

/// The paper's recipe: its method as written (the Table's hyperparameters, the paper's rewards,
/// no cooperation shaping, no averaging, no double DQN, the last network of each run rather
/// than the best evaluated one: `--eval-every 0`) plus, where the paper is silent, the
/// authors' agent conventions (`../shared/reference/authors-policies/README.md`): RMSprop, MSE,
/// a hard target copy every 1000 gradient steps, ε falling linearly per gradient step (by the
/// paper's "decay 1e-5", to 0.01), minibatches without replacement. Three stages: the driving
/// network (the paper's early stop), then the 1h5t selection and the 2h5t cooperative networks
/// with it as driver, side by side.
///
/// Two readings had to be chosen: the paper's C (1 and 10) has no unit and the authors' code
/// copies every 1000 learning steps, so C = 1000 gradient steps is used (the issue's reading);
/// the paper gives the ε decay as "1e-5" without its form and the authors' code decays
/// linearly (by 5e-7), so the paper's number is used in the authors' form. A third reading
/// is [`PaperOptions::gradient_step_per`]: one gradient step per decision of all the herders
/// (the default since session 27), or one per herder transition (the recipe before it).
pub fn paper(out: &Path, size: Size, extra: &Passthrough) -> anyhow::Result<Vec<Stage>> {
    paper_with(out, size, extra, &PaperOptions::default())
}

/// How often the paper recipe's selection stages take a gradient step, where neither the paper
/// nor the authors' public code says: the paper only says that "all herders add transition
/// vectors ... to a shared replay buffer".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum GradientStepPer {
    /// One gradient step per decision, after all the herders have stored their transitions
    /// (`--train-freq n_herders`), as a loop that calls the agent's `learn()` once per
    /// environment step does. The default since session 27: over six training seeds of the
    /// 2h5t stage under the shipped driver it gave CM 0.873–0.933 (mean 0.907) against
    /// 0.836–0.901 (mean 0.870) for [`GradientStepPer::Transition`] (docs/REPRODUCTION.md §3).
    #[default]
    Decision,
    /// One gradient step per herder transition (`--train-freq 1`): twice as many steps at
    /// 2h5t, so ε reaches its floor and the 1000-step target copies come after half as many
    /// decisions. The recipe until session 26 (its documented paper-recipe runs).
    Transition,
}

/// What the paper's "target network update C" (1 for the driving network, 10 for the selection
/// networks, without a unit) counts in the paper recipe.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum TargetCopy {
    /// A hard copy every 1000 gradient steps in every stage, as the authors' agent code does
    /// (the issue's reading; the default).
    #[default]
    Authors,
    /// The paper's Table read in episodes: a hard copy after every episode of the driving
    /// stage (C = 1) and after every 10th episode of the 1h5t and 2h5t stages (C = 10).
    TableEpisodes,
}

/// Options of the paper recipe: readings where the paper is silent, and departures from it
/// in the driving stage ([`PaperOptions::driving`]). `Default` is `train_all --recipe paper`'s
/// recipe.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PaperOptions {
    /// How often the 1h5t and 2h5t stages take a gradient step (the same at 1h5t, with one
    /// herder).
    pub gradient_step_per: GradientStepPer,
    /// ε's fall per gradient step in the 1h5t and 2h5t stages (linear, to 0.01). `None`: the
    /// paper's "decay 1e-5"; `Some(5e-7)` is the rate in the authors' agent code.
    pub exploration_decay: Option<f64>,
    /// What C counts.
    pub target_copy: TargetCopy,
    /// Departures from the paper in its driving stage (none by default: the stage as written).
    pub driving: DrivingDepartures,
    /// Departures from the paper in its 2h5t cooperative stage (none by default).
    pub cooperative: CooperativeDepartures,
    /// A driving network to use instead of training one: the driving stage then copies it
    /// into `<out>/driving/` (a one-network [`average_networks`],
    /// which keeps its sidecar) and the 1h5t and 2h5t stages and the Table use it, e.g. the
    /// shipped driver, to ask what the paper's method makes of the selection layer under a
    /// driver that works (its own driving stage gives 17 % at 1h1t here).
    pub driver: Option<PathBuf>,
}

/// Departures from the paper in the paper recipe's driving stage, each `None` by default (the
/// paper's choice), each a `train_all --paper-driving-*` option. Sessions 28–30 measured what
/// each changes (docs/REPRODUCTION.md §3).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DrivingDepartures {
    /// The replay capacity instead of the paper's Table's 10,000 transitions (about five of
    /// its 2000-step episodes; session 13 found it the choice that stops the driving stage
    /// learning here).
    pub buffer_size: Option<usize>,
    /// Let ε fall linearly by this much per gradient step from the Table's 0.1 to 0.01, as the
    /// authors' agent template does (5e-7); the Table gives this network no decay, so by
    /// default ε stays 0.1.
    pub exploration_decay: Option<f64>,
    /// Keep the network of the best greedy evaluation (100 episodes of the validation protocol
    /// every this many training episodes, as the shipped recipe's stage 1 does) instead of the
    /// run's last network, the paper's result (the evaluations use their own random streams,
    /// so the training run is the same).
    pub eval_every: Option<u64>,
    /// With `eval_every`: each evaluation also runs this many P2P episodes at 2h5t with the
    /// network as driver, and the best mean of the two success rates is kept (the shipped
    /// recipe's driving stage 2 rule: a driver that works among other targets).
    pub eval_p2p_episodes: Option<u64>,
    /// Draw the training episodes' initial positions in squares of these half-widths, cycled
    /// every four episodes (`train_driving --ic-half-widths`, e.g. `[50, 100]` as the shipped
    /// recipe's stage 2), instead of the one square of half-width L/2 = 50 that the trainer
    /// reads the paper's "uniformly across the plane" as (the plane's own square has half-width
    /// L = 100, too far for many 2000-step episodes): the driver then also learns the far-away
    /// targets that other herders push out in multi-target episodes.
    pub ic_half_widths: Option<Vec<f64>>,
    /// The training episodes' horizon N_h instead of the paper's 2000 (e.g. 4000, so that the
    /// episodes that start far away can finish; the evaluations keep the validation protocol's).
    pub horizon: Option<u64>,
}

/// Departures from the paper in the paper recipe's 2h5t cooperative stage, each `None` by
/// default (the paper's choice: the run's last network after the Table's 10,000 episodes), each
/// a `train_all --paper-cooperative-*` option. Session 31 measured them (docs/REPRODUCTION.md §3).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CooperativeDepartures {
    /// Evaluate the greedy network every this many training episodes (the validation protocol,
    /// n_w = 1) and keep one of the evaluated networks by [`CooperativeDepartures::keep`]
    /// instead of the last one (the evaluations use their own random streams, so the training
    /// run is the same).
    pub eval_every: Option<u64>,
    /// With `eval_every`: episodes per evaluation instead of the trainer's 30.
    pub eval_episodes: Option<u64>,
    /// With `eval_every`: which evaluation is kept instead of the trainer's rule
    /// ([`EvalKeep::Fastest`]); [`EvalKeep::MostCooperative`] keeps the highest CM among those
    /// that succeed in every episode, for the CM goal.
    pub keep: Option<EvalKeep>,
    /// Training episodes instead of the Table's 10,000 (a longer budget for a run whose
    /// cooperation emerges late; a `--quick` run keeps its 4).
    pub episodes: Option<u64>,
}

impl CooperativeDepartures {
    /// The departures given, as train_all's options (to name them in errors).
    fn given(&self) -> Vec<String> {
        [
            self.eval_every
                .map(|e| format!("--paper-cooperative-eval-every {e}")),
            self.eval_episodes
                .map(|e| format!("--paper-cooperative-eval-episodes {e}")),
            self.keep
                .map(|k| format!("--paper-cooperative-eval-keep {}", k.name())),
            self.episodes
                .map(|e| format!("--paper-cooperative-episodes {e}")),
        ]
        .into_iter()
        .flatten()
        .collect()
    }

    /// The trainer flags that replace the stage's `--eval-every 0 --episodes {episodes}`.
    fn flags(&self, episodes: u64, quick: bool) -> anyhow::Result<String> {
        let mut f = match self.eval_every {
            None => {
                if self.eval_episodes.is_some() || self.keep.is_some() {
                    anyhow::bail!(
                        "paper cooperative.eval_episodes and .keep (--paper-cooperative-eval-episodes, --paper-cooperative-eval-keep) choose among the 2h5t stage's evaluations: give --paper-cooperative-eval-every too"
                    );
                }
                "--eval-every 0".to_string()
            }
            Some(0) => anyhow::bail!(
                "paper cooperative.eval_every (--paper-cooperative-eval-every) must be at least 1 (leave it out for the run's last network, the paper's)"
            ),
            Some(e) => format!("--eval-every {e}"),
        };
        match self.eval_episodes {
            None => {}
            Some(0) => anyhow::bail!(
                "paper cooperative.eval_episodes (--paper-cooperative-eval-episodes) must be at least 1"
            ),
            Some(e) => f += &format!(" --eval-episodes {e}"),
        }
        if let Some(k) = self.keep {
            f += &format!(" --eval-keep {}", k.name());
        }
        let episodes = match self.episodes {
            Some(0) => anyhow::bail!(
                "paper cooperative.episodes (--paper-cooperative-episodes) must be at least 1"
            ),
            Some(e) if !quick => e,
            _ => episodes,
        };
        Ok(format!("{f} --episodes {episodes}"))
    }
}

/// The error context of a paper-recipe stage planned with `given` departures (train_all's
/// options): a value refused by the stage's own check is traced to the option that set it.
fn departures_context(stage: &str, given: &[String]) -> String {
    if given.is_empty() {
        format!("the paper recipe's {stage} stage")
    } else {
        format!("the paper recipe's {stage} stage with {}", given.join(" "))
    }
}

/// A paper option's ε fall per gradient step, checked: a finite number in (0, 1) (ε starts
/// at most at 1, so a fall of 1 or more per step is no ramp). One check for both the
/// selection stages' and the driving stage's option; the plan's check of each stage's
/// `DqnConfig` then refuses a ramp too long to count.
fn exploration_decay(name: &str, d: f64) -> anyhow::Result<f64> {
    if d.is_finite() && d > 0.0 && d < 1.0 {
        Ok(d)
    } else {
        anyhow::bail!("paper {name} must be a finite number in (0, 1), got {d}")
    }
}

/// [`paper`] with `options` (the default options give the same stages).
///
/// ```
/// use std::path::Path;
/// use shepherd_rl::training::recipe::{self, DrivingDepartures, GradientStepPer, PaperOptions, Passthrough, Size};
///
/// let out = Path::new("runs/paper");
/// let per = |g| PaperOptions { gradient_step_per: g, ..Default::default() };
/// let decision = recipe::paper_with(out, Size::Full, &Passthrough::default(), &per(GradientStepPer::Decision))?;
/// let transition = recipe::paper_with(out, Size::Full, &Passthrough::default(), &per(GradientStepPer::Transition))?;
/// assert!(decision[2].command.contains("--herders 2 ") && decision[2].command.contains("--train-freq 2 "));
/// assert_eq!(decision[2].command.matches("--herders").count(), 1);
/// assert!(!transition[2].command.contains("--train-freq"));
/// // With one herder a decision is one transition: the 1h5t stage is the same.
/// assert_eq!(decision[1].command, transition[1].command);
/// // The authors' ε rate instead of the paper's 1e-5; a rate that is no rate is refused.
/// let slow = PaperOptions { exploration_decay: Some(5e-7), ..Default::default() };
/// let slow = recipe::paper_with(out, Size::Full, &Passthrough::default(), &slow)?;
/// assert!(slow[2].command.contains("--exploration-decay 0.0000005 "));
/// let bad = PaperOptions { exploration_decay: Some(f64::NAN), ..Default::default() };
/// assert!(recipe::paper_with(out, Size::Full, &Passthrough::default(), &bad).is_err());
/// // A given driver instead of the paper's driving stage: copied, then used by both stages.
/// let shipped = PaperOptions {
///     driver: Some("crates/shepherd-policy/pretrained/driving.safetensors".into()),
///     ..Default::default()
/// };
/// let given = recipe::paper_with(out, Size::Full, &Passthrough::default(), &shipped)?;
/// assert!(given[0].command.starts_with("average_networks crates/shepherd-policy/pretrained/driving.safetensors --out runs/paper/driving/"));
/// assert_eq!(given[2].command, decision[2].command);
/// // The Table's C in episodes: 1 for the driving stage, 10 for the selection stages.
/// let table = PaperOptions { target_copy: recipe::TargetCopy::TableEpisodes, ..Default::default() };
/// let table = recipe::paper_with(out, Size::Full, &Passthrough::default(), &table)?;
/// assert!(table[0].command.contains("--target-update-unit episodes --target-update-interval 1 "));
/// assert!(table[2].command.contains("--target-update-unit episodes --target-update-interval 10 "));
/// let missing = PaperOptions { driver: Some("no/such.safetensors".into()), ..Default::default() };
/// assert!(recipe::paper_with(out, Size::Full, &Passthrough::default(), &missing).is_err());
/// // Two departures in the driving stage: a bigger buffer and the authors' ε ramp.
/// let driving = |d: DrivingDepartures| PaperOptions { driving: d, ..Default::default() };
/// let learns = driving(DrivingDepartures {
///     buffer_size: Some(100_000),
///     exploration_decay: Some(5e-7),
///     ..Default::default()
/// });
/// let learns = recipe::paper_with(out, Size::Full, &Passthrough::default(), &learns)?;
/// assert!(learns[0].command.contains(" --buffer-size 100000 --exploration-clock gradient-steps --exploration-decay 0.0000005 "));
/// assert_eq!(learns[2].command, decision[2].command);
/// // A third: the network of the best greedy evaluation instead of the last one.
/// let best = driving(DrivingDepartures { eval_every: Some(50), ..Default::default() });
/// let best = recipe::paper_with(out, Size::Full, &Passthrough::default(), &best)?;
/// assert_eq!(best[0].command, decision[0].command.replace("--eval-every 0 ", "--eval-every 50 "));
/// let never = driving(DrivingDepartures { eval_every: Some(0), ..Default::default() });
/// assert!(recipe::paper_with(out, Size::Full, &Passthrough::default(), &never).is_err());
/// // Each evaluation also as P2P's driver at 2h5t (only with the evaluations).
/// let p2p = driving(DrivingDepartures { eval_every: Some(50), eval_p2p_episodes: Some(100), ..Default::default() });
/// let p2p = recipe::paper_with(out, Size::Full, &Passthrough::default(), &p2p)?;
/// assert!(p2p[0].command.contains(" --eval-p2p-episodes 100 --eval-every 50 "));
/// let alone = driving(DrivingDepartures { eval_p2p_episodes: Some(100), ..Default::default() });
/// assert!(recipe::paper_with(out, Size::Full, &Passthrough::default(), &alone).is_err());
/// // A fourth: a wider initial domain (cycled squares) and a longer horizon for training.
/// let wide = driving(DrivingDepartures { ic_half_widths: Some(vec![50.0, 100.0]), horizon: Some(4000), ..Default::default() });
/// let wide = recipe::paper_with(out, Size::Full, &Passthrough::default(), &wide)?;
/// assert!(wide[0].command.contains(" --ic-half-widths 50,100 --horizon 4000 --eval-every 0 "));
/// assert_eq!(wide[2].command, decision[2].command);
/// // Each width must lie within the model's domain (the plane's square, half-width L = 100).
/// let outside = driving(DrivingDepartures { ic_half_widths: Some(vec![50.0, 1e6]), ..Default::default() });
/// let e = recipe::paper_with(out, Size::Full, &Passthrough::default(), &outside).unwrap_err();
/// assert!(format!("{e:#}").contains("--paper-driving-ic-half-widths 50,1000000"));
/// // A buffer smaller than the 1000 transitions learning starts at is refused, named.
/// let tiny = driving(DrivingDepartures { buffer_size: Some(10), ..Default::default() });
/// let e = recipe::paper_with(out, Size::Full, &Passthrough::default(), &tiny).unwrap_err();
/// assert!(format!("{e:#}").contains("--paper-driving-buffer-size"));
/// // Nothing to change when a driver is given instead of trained.
/// let both = PaperOptions { driving: DrivingDepartures { buffer_size: Some(100_000), ..Default::default() }, ..shipped };
/// assert!(recipe::paper_with(out, Size::Full, &Passthrough::default(), &both).is_err());
/// // In the 2h5t stage: the most cooperative of its evaluations, and a longer budget.
/// use shepherd_rl::training::{keep::EvalKeep, recipe::CooperativeDepartures};
/// let coop = |c: CooperativeDepartures| PaperOptions { cooperative: c, ..Default::default() };
/// let kept = coop(CooperativeDepartures {
///     eval_every: Some(250),
///     eval_episodes: Some(100),
///     keep: Some(EvalKeep::MostCooperative),
///     episodes: Some(20_000),
/// });
/// let kept = recipe::paper_with(out, Size::Full, &Passthrough::default(), &kept)?;
/// assert!(kept[2].command.contains(" --eval-every 250 --eval-episodes 100 --eval-keep most-cooperative --episodes 20000 "));
/// assert_eq!(kept[1].command, decision[1].command);
/// let alone = coop(CooperativeDepartures { keep: Some(EvalKeep::MostCooperative), ..Default::default() });
/// let e = recipe::paper_with(out, Size::Full, &Passthrough::default(), &alone).unwrap_err();
/// assert!(format!("{e:#}").contains("--paper-cooperative-eval-every"));
/// # Ok::<(), anyhow::Error>(())
/// ```
pub fn paper_with(
    out: &Path,
    size: Size,
    extra: &Passthrough,
    options: &PaperOptions,
) -> anyhow::Result<Vec<Stage>> {
    no_whitespace("--out", out)?;
    let p = |stage: &str, file: &str| out.join(stage).join(file).display().to_string();
    let quick = size == Size::Quick;
    let n = |full: u64, quick_n: u64| if quick { quick_n } else { full };
    let copy = |table_c: u64| match options.target_copy {
        TargetCopy::Authors => {
            "--target-update-unit gradient-steps --target-update-interval 1000".to_string()
        }
        TargetCopy::TableEpisodes => {
            format!("--target-update-unit episodes --target-update-interval {table_c}")
        }
    };
    let authors = "--optimizer rmsprop --loss mse --replay-sampling without-replacement";
    let (copy_driving, copy_selection) = (copy(1), copy(10));
    let driving_trainer = |f: String, shrink: &str| -> Vec<String> {
        let mut v = flags(&(f + shrink));
        v.extend(extra.all.iter().cloned());
        v
    };
    let selection_trainer = |f: String, shrink: &str| -> Vec<String> {
        let mut v = flags(&(f + shrink));
        v.extend(extra.all.iter().chain(&extra.selection).cloned());
        v
    };
    let shrink_driving = if quick {
        " --horizon 300 --learning-starts 100"
    } else {
        ""
    };
    let shrink_selection = if quick {
        " --horizon 600 --nw 20 --learning-starts 20"
    } else {
        ""
    };
    let decay = match options.exploration_decay {
        None => String::new(),
        Some(d) => format!(
            " --exploration-decay {}",
            exploration_decay("exploration_decay (--paper-exploration-decay)", d)?
        ),
    };
    let selection = |herders: u64, tail: String| {
        // One herder decides alone: then a decision is one transition and the flag's default
        // (1) is left out of the command.
        let train_freq = match options.gradient_step_per {
            GradientStepPer::Decision if herders > 1 => format!(" --train-freq {herders}"),
            _ => String::new(),
        };
        format!(
            "--seed 0 --herders {herders} --driver {} {authors} {copy_selection} \
             --exploration-schedule linear \
             --exploration-clock gradient-steps{decay}{train_freq} {tail}",
            p("driving", "driving.safetensors"),
        )
    };
    let cooperative_departures = options.cooperative.given();
    let cooperative_tail = options
        .cooperative
        .flags(n(10_000, 4), quick)
        .with_context(|| "the paper recipe's cooperative stage")?;
    // The driving stage's departures given, as train_all's options: one list names them in the
    // stage's error context and decides whether `--paper-driver` leaves them nothing to change.
    let dep = &options.driving;
    let widths = |w: &[f64]| w.iter().map(f64::to_string).collect::<Vec<_>>().join(",");
    let driving_departures: Vec<String> = [
        dep.buffer_size
            .map(|b| format!("--paper-driving-buffer-size {b}")),
        dep.exploration_decay
            .map(|d| format!("--paper-driving-exploration-decay {d}")),
        dep.eval_every
            .map(|e| format!("--paper-driving-eval-every {e}")),
        dep.eval_p2p_episodes
            .map(|k| format!("--paper-driving-eval-p2p-episodes {k}")),
        dep.ic_half_widths
            .as_deref()
            .map(|w| format!("--paper-driving-ic-half-widths {}", widths(w))),
        dep.horizon.map(|h| format!("--paper-driving-horizon {h}")),
    ]
    .into_iter()
    .flatten()
    .collect();
    let driving = match &options.driver {
        None => {
            let mut departures = String::new();
            if let Some(b) = dep.buffer_size {
                departures += &format!(" --buffer-size {b}");
            }
            if let Some(d) = dep.exploration_decay {
                let d = exploration_decay(
                    "driving.exploration_decay (--paper-driving-exploration-decay)",
                    d,
                )?;
                departures +=
                    &format!(" --exploration-clock gradient-steps --exploration-decay {d}");
            }
            let eval_every = match dep.eval_every {
                None => 0,
                Some(0) => anyhow::bail!(
                    "paper driving.eval_every (--paper-driving-eval-every) must be at least 1 \
                     (leave it out for the run's last network, the paper's)"
                ),
                Some(e) => e,
            };
            match dep.eval_p2p_episodes {
                None => {}
                Some(_) if dep.eval_every.is_none() => anyhow::bail!(
                    "paper driving.eval_p2p_episodes (--paper-driving-eval-p2p-episodes) adds to \
                     the driving stage's evaluations: give --paper-driving-eval-every too"
                ),
                Some(0) => anyhow::bail!(
                    "paper driving.eval_p2p_episodes (--paper-driving-eval-p2p-episodes) must be \
                     at least 1"
                ),
                Some(k) => departures += &format!(" --eval-p2p-episodes {k}"),
            }
            match dep.ic_half_widths.as_deref() {
                None => {}
                // (Each width is checked against the model's domain by the stage's own check.)
                Some([]) => anyhow::bail!(
                    "paper driving.ic_half_widths (--paper-driving-ic-half-widths) is empty"
                ),
                Some(w) => departures += &format!(" --ic-half-widths {}", widths(w)),
            }
            match dep.horizon {
                None => {}
                Some(0) => anyhow::bail!(
                    "paper driving.horizon (--paper-driving-horizon) must be at least 1"
                ),
                Some(h) => departures += &format!(" --horizon {h}"),
            }
            stage(
                "driving",
                &[],
                "train_driving",
                driving_trainer(
                    format!(
                        "--seed 0 {authors} {copy_driving}{departures} --eval-every {eval_every} \
                         --step-threads 2 --episodes {}",
                        n(2000, 4)
                    ),
                    shrink_driving,
                ),
                out,
            )
            .with_context(|| departures_context("driving", &driving_departures))?
        }
        Some(_) if !driving_departures.is_empty() => anyhow::bail!(
            "paper driver (--paper-driver) replaces the driving stage, so \
             the --paper-driving-* options have nothing to change; give one or the other"
        ),
        Some(file) => {
            no_whitespace("paper driver (--paper-driver)", file)?;
            let file = file.display().to_string();
            if !Path::new(&file).is_file() {
                anyhow::bail!("paper driver (--paper-driver) '{file}' is not a file");
            }
            stage(
                "driving",
                &[],
                "average_networks",
                vec![file, "--out".into(), p("driving", "driving.safetensors")],
                out,
            )?
        }
    };
    Ok(vec![
        driving,
        stage(
            "selection",
            &["driving"],
            "train_selection",
            selection_trainer(
                selection(1, format!("--eval-every 0 --episodes {}", n(20_000, 4))),
                shrink_selection,
            ),
            out,
        )?,
        stage(
            "cooperative",
            &["driving"],
            "train_cooperative",
            selection_trainer(selection(2, cooperative_tail), shrink_selection),
            out,
        )
        .with_context(|| departures_context("cooperative", &cooperative_departures))?,
    ])
}

/// Adds `offset` to the training seed of every trainer stage in `stages` (`train_all --seed`):
/// the same recipe from another random initialisation and another stream of training episodes,
/// to ask whether its results depend on the training seed. The validation seeds (the Table's,
/// `select_driver`'s, the trainers' evaluation seed) do not move, so the runs are compared on
/// the same episodes. `offset` 0 leaves the recipe as it is.
///
/// ```
/// use std::path::Path;
/// use shepherd_rl::training::recipe::{self, Passthrough, Size};
///
/// let mut stages = recipe::shipped(Path::new("runs/s1"), Size::Full, &Passthrough::default())?;
/// recipe::shift_training_seeds(&mut stages, 1)?;
/// assert!(stages[0].command.starts_with("train_driving --seed 1 "));
/// assert!(recipe::shift_training_seeds(&mut stages, u64::MAX).is_err());
/// # Ok::<(), anyhow::Error>(())
/// ```
pub fn shift_training_seeds(stages: &mut [Stage], offset: u64) -> anyhow::Result<()> {
    // Checked first, so that an error leaves `stages` as they were.
    for st in stages.iter() {
        if let Some(seed) = training_seed(&st.task) {
            seed.checked_add(offset).ok_or_else(|| {
                anyhow::anyhow!(
                    "--seed {offset}: stage {}'s training seed {seed} + {offset} overflows u64",
                    st.name
                )
            })?;
        }
    }
    for st in stages.iter_mut() {
        let seed = match &mut st.task {
            Task::Driving(a) => &mut a.seed,
            Task::Selection(a) => &mut a.seed,
            Task::Average(_) | Task::Select(_) | Task::Table(_) => continue,
        };
        *seed += offset;
        let shifted = *seed;
        let mut words: Vec<String> = st.command.split(' ').map(String::from).collect();
        let at = words
            .iter()
            .position(|w| w == "--seed")
            .filter(|&i| i + 1 < words.len())
            .ok_or_else(|| anyhow::anyhow!("stage {}'s command has no --seed", st.name))?;
        words[at + 1] = shifted.to_string();
        st.command = words.join(" ");
    }
    Ok(())
}

fn training_seed(task: &Task) -> Option<u64> {
    match task {
        Task::Driving(a) => Some(a.seed),
        Task::Selection(a) => Some(a.seed),
        Task::Average(_) | Task::Select(_) | Task::Table(_) => None,
    }
}

const PLAN_FILE: &str = "recipe.json";

/// Writes `stages` to `<out>/recipe.json`, so that a resumed run follows the plan it started
/// with (whatever flags the resuming command gives, or a later version's recipe).
pub fn save_plan(out: &Path, stages: &[Stage]) -> anyhow::Result<()> {
    write_atomic(&out.join(PLAN_FILE), &serde_json::to_vec_pretty(stages)?)?;
    Ok(())
}

/// The plan [`save_plan`] wrote into `out`, if there is one.
pub fn load_plan(out: &Path) -> anyhow::Result<Option<Vec<Stage>>> {
    let p = out.join(PLAN_FILE);
    if !p.exists() {
        return Ok(None);
    }
    Ok(Some(super::read_json(&p)?))
}

/// What `<out>/<stage>/stage.json` records once a stage has finished.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageReport {
    /// The stage.
    pub name: String,
    /// Its command line.
    pub command: String,
    /// Its seed (trainers).
    pub seed: Option<u64>,
    /// Wall seconds (all invocations of a resumed stage).
    pub wall_s: f64,
    /// Episodes run (trainers).
    pub episodes: Option<u64>,
    /// The network it produced.
    pub result: PathBuf,
    /// How that network was chosen, from the trainer's `run.json` (`selected`,
    /// `best_eval_episode`, …), or the averaging summary.
    pub selected: serde_json::Value,
    /// When its last invocation started, in seconds from the start of the [`run`] that ran it
    /// (with [`finished_s`](Self::finished_s), the recipe's timeline: which stages ran side by
    /// side, which waited). `None` in a `stage.json` written before session 35.
    #[serde(default)]
    pub started_s: Option<f64>,
    /// When it finished, in seconds from the start of the [`run`] that ran it.
    #[serde(default)]
    pub finished_s: Option<f64>,
}

const STAGE_FILE: &str = "stage.json";

/// A resumed stage runs to its end on the thread counts its plan gives.
fn resume_options(torch_threads: i32, step_threads: u8) -> ResumeOptions {
    ResumeOptions {
        max_seconds: None,
        torch_threads,
        step_threads,
    }
}

fn selected_of(run_json: &Path) -> serde_json::Value {
    let Ok(text) = fs::read_to_string(run_json) else {
        return serde_json::Value::Null;
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return serde_json::Value::Null;
    };
    let keys = [
        "selected",
        "best_eval_episode",
        "best_eval_success",
        "best_eval_settling_time",
        "early_stop_episode",
    ];
    serde_json::Value::Object(
        keys.iter()
            .filter_map(|k| Some((k.to_string(), v.get(*k)?.clone())))
            .collect(),
    )
}

fn run_stage(
    stage: &Stage,
    out: &Path,
    resume: bool,
    stop: &StopSignal,
    run_started: Instant,
) -> anyhow::Result<Option<StageReport>> {
    let dir = out.join(&stage.name);
    let resumable = resume && Checkpoints::of(&dir).latest()?.is_some();
    let started = Instant::now();
    let report = |seed, wall_s, episodes, result: PathBuf, selected| StageReport {
        name: stage.name.clone(),
        command: stage.command.clone(),
        seed,
        wall_s,
        episodes,
        result,
        selected,
        started_s: Some(started.duration_since(run_started).as_secs_f64()),
        finished_s: Some(run_started.elapsed().as_secs_f64()),
    };
    // A stage that runs once to its end (averaging, choosing): its one-line summary.
    let one_shot = |summary: String, out: &Path| {
        report(
            None,
            started.elapsed().as_secs_f64(),
            None,
            out.to_path_buf(),
            serde_json::Value::String(summary),
        )
    };
    let r = match &stage.task {
        Task::Driving(args) => {
            let run = if resumable {
                resume_driving(
                    &dir,
                    &resume_options(args.torch_threads, args.step_threads),
                    stop,
                )?
            } else {
                let mut a = (**args).clone();
                a.force = resume; // a stage killed before its first checkpoint starts again
                train_driving(&a, stop)?
            };
            let finished = run.early_stop_episode.is_some() || run.episodes >= args.episodes;
            finished.then(|| {
                report(
                    Some(args.seed),
                    run.wall_s,
                    Some(run.episodes),
                    dir.join("driving.safetensors"),
                    selected_of(&dir.join("run.json")),
                )
            })
        }
        Task::Selection(args) => {
            let run = if resumable {
                resume_selection(
                    &dir,
                    &resume_options(args.torch_threads, args.step_threads),
                    stop,
                )?
            } else {
                let mut a = (**args).clone();
                a.force = resume;
                train_selection_until(&a, load_driver(&a)?, stop)?
            };
            (run.episodes >= args.episodes).then(|| {
                report(
                    Some(args.seed),
                    run.wall_s,
                    Some(run.episodes),
                    dir.join(format!("{}.safetensors", args.name)),
                    selected_of(&dir.join("run.json")),
                )
            })
        }
        Task::Average(args) => Some(one_shot(average_networks(args)?, &args.out)),
        Task::Select(args) => Some(one_shot(select_driver(args)?, &args.out)),
        Task::Table(args) => Some(one_shot(table_row(args)?.line(), &args.out)),
    };
    if let Some(r) = &r {
        write_atomic(&dir.join(STAGE_FILE), &serde_json::to_vec_pretty(r)?)?;
    }
    Ok(r)
}

/// Runs `stages` into `out`, up to `jobs` at once where their dependencies allow; with
/// `resume`, finished stages are skipped and interrupted trainers resumed. Returns the
/// stages' reports in recipe order, or `None` for stages that did not finish (stopped by
/// `stop`).
pub fn run(
    stages: &[Stage],
    out: &Path,
    jobs: usize,
    resume: bool,
    stop: &StopSignal,
) -> anyhow::Result<Vec<Option<StageReport>>> {
    if jobs == 0 {
        anyhow::bail!("jobs must be >= 1 (stages run at once), got 0");
    }
    let names: HashSet<&str> = stages.iter().map(|s| s.name.as_str()).collect();
    for s in stages {
        if let Some(n) = s.needs.iter().find(|n| !names.contains(n.as_str())) {
            anyhow::bail!("stage {} needs unknown stage {n}", s.name);
        }
    }
    let mut reports: BTreeMap<String, StageReport> = BTreeMap::new();
    if resume {
        for s in stages {
            let f = out.join(&s.name).join(STAGE_FILE);
            if f.exists() {
                let r: StageReport = super::read_json(&f)?;
                eprintln!("train_all: {} finished before, skipped", s.name);
                reports.insert(s.name.clone(), r);
            }
        }
    }
    let run_started = Instant::now();
    let mut running: HashSet<String> = HashSet::new();
    let mut failed: Option<anyhow::Error> = None;
    let mut stopped = false;
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let (tx, rx) = std::sync::mpsc::channel::<(String, anyhow::Result<Option<StageReport>>)>();
        loop {
            if failed.is_none() && !stopped && !stop.raised() {
                for s in stages {
                    if running.len() >= jobs {
                        break;
                    }
                    let ready = !reports.contains_key(&s.name)
                        && !running.contains(&s.name)
                        && s.needs.iter().all(|n| reports.contains_key(n));
                    if ready {
                        eprintln!("train_all: starting {}: {}", s.name, s.command);
                        running.insert(s.name.clone());
                        let tx = tx.clone();
                        scope.spawn(move || {
                            let r = run_stage(s, out, resume, stop, run_started);
                            let _ = tx.send((s.name.clone(), r));
                        });
                    }
                }
            }
            if running.is_empty() {
                break;
            }
            let (name, r) = rx.recv()?;
            running.remove(&name);
            match r {
                Ok(Some(rep)) => {
                    eprintln!(
                        "train_all: {} finished in {:.0} s (at {:.0} s) -> {}",
                        name,
                        rep.wall_s,
                        rep.finished_s.unwrap_or(f64::NAN),
                        rep.result.display()
                    );
                    reports.insert(name, rep);
                }
                Ok(None) => {
                    eprintln!("train_all: {name} stopped before its end (resume to continue)");
                    stopped = true;
                }
                Err(e) => {
                    eprintln!("train_all: {name} failed: {e:#}");
                    failed.get_or_insert(e.context(format!("stage {name}")));
                }
            }
        }
        Ok(())
    })?;
    if let Some(e) = failed {
        return Err(e);
    }
    Ok(stages
        .iter()
        .map(|s| reports.get(&s.name).cloned())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Stage `name` of `stages` and its selection trainer's arguments.
    fn selection_stage<'a>(stages: &'a [Stage], name: &str) -> (&'a Stage, &'a SelectionArgs) {
        let s = stages.iter().find(|s| s.name == name).unwrap();
        match &s.task {
            Task::Selection(a) => (s, a),
            _ => panic!("{name} is not a selection stage"),
        }
    }

    fn driver_of(stages: &[Stage], name: &str) -> (Vec<String>, PathBuf) {
        let (s, a) = selection_stage(stages, name);
        (s.needs.clone(), a.driver.clone().unwrap())
    }

    /// The quick shipped recipe into `runs/x` with the selection stages under `driver`.
    fn quick_under(driver: SelectionDriver) -> Vec<Stage> {
        let options = ShippedOptions {
            selection_driver: driver,
            ..Default::default()
        };
        shipped_with(
            Path::new("runs/x"),
            Size::Quick,
            &Passthrough::default(),
            &options,
        )
        .unwrap()
    }

    fn commands(stages: &[Stage]) -> Vec<String> {
        stages.iter().map(|s| s.command.clone()).collect()
    }

    #[test]
    fn an_out_with_whitespace_is_refused_by_both_recipes() {
        let out = Path::new("my runs/x");
        let e = shipped(out, Size::Full, &Passthrough::default()).unwrap_err();
        assert!(e.to_string().starts_with("--out 'my runs/x'"), "{e}");
        assert!(paper(out, Size::Full, &Passthrough::default()).is_err());
        assert!(paper(Path::new(""), Size::Full, &Passthrough::default()).is_err());
    }

    #[test]
    fn a_flag_no_agent_can_take_is_refused_when_the_recipe_is_planned() {
        let out = Path::new("runs/x");
        // Passed on to every trainer: refused at the first trainer stage, named.
        let zero_batch = Passthrough {
            all: vec!["--batch-size".into(), "0".into()],
            ..Default::default()
        };
        let e = shipped(out, Size::Full, &zero_batch).unwrap_err();
        let e = format!("{e:#}");
        assert!(
            e.contains("stage driving-1 (train_driving)") && e.contains("batch_size"),
            "{e}"
        );
        let e = format!("{:#}", paper(out, Size::Full, &zero_batch).unwrap_err());
        assert!(e.contains("stage driving (train_driving)"), "{e}");
        // An ε ramp too long to count, passed on to the selection stages only: paper_with's
        // own check (finite, in (0, 1)) lets it through; the plan's check refuses it.
        let slow = PaperOptions {
            exploration_decay: Some(1e-300),
            ..Default::default()
        };
        let e = paper_with(out, Size::Full, &Passthrough::default(), &slow).unwrap_err();
        let e = format!("{e:#}");
        assert!(
            e.contains("stage selection (train_selection)") && e.contains("exploration"),
            "{e}"
        );
    }

    #[test]
    fn an_environment_no_trainer_can_build_is_refused_when_the_recipe_is_planned() {
        let out = Path::new("runs/x");
        let pass = |flags: &[&str]| Passthrough {
            all: flags.iter().map(|f| f.to_string()).collect(),
            ..Default::default()
        };
        // Passed on to every trainer: refused at the first stage that takes it, named.
        let e = format!(
            "{:#}",
            shipped(out, Size::Full, &pass(&["--settle-steps", "0"])).unwrap_err()
        );
        assert!(
            e.contains("stage driving-1 (train_driving)") && e.contains("settle_steps"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            paper(out, Size::Full, &pass(&["--settle-steps", "0"])).unwrap_err()
        );
        assert!(
            e.contains("stage driving (train_driving)") && e.contains("settle_steps"),
            "{e}"
        );
        // Passed on to the selection stages only (the driving stages have one target).
        let none = Passthrough {
            selection: vec!["--targets".into(), "0".into()],
            ..Default::default()
        };
        let e = format!("{:#}", shipped(out, Size::Full, &none).unwrap_err());
        assert!(
            e.contains("(train_selection)") && e.contains("targets"),
            "{e}"
        );
    }

    #[test]
    fn both_exploration_decay_options_take_only_a_fall_in_zero_to_one() {
        let out = Path::new("runs/x");
        let plan = |o: PaperOptions| paper_with(out, Size::Full, &Passthrough::default(), &o);
        for d in [1.0, 1.5, 0.0, -1e-5, f64::NAN, f64::INFINITY] {
            let selection = plan(PaperOptions {
                exploration_decay: Some(d),
                ..Default::default()
            });
            let e = format!("{:#}", selection.unwrap_err());
            assert!(
                e.contains("--paper-exploration-decay") && e.contains("(0, 1)"),
                "{e}"
            );
            let driving = plan(PaperOptions {
                driving: DrivingDepartures {
                    exploration_decay: Some(d),
                    ..Default::default()
                },
                ..Default::default()
            });
            let e = format!("{:#}", driving.unwrap_err());
            assert!(
                e.contains("--paper-driving-exploration-decay") && e.contains("(0, 1)"),
                "{e}"
            );
        }
        let fine = plan(PaperOptions {
            driving: DrivingDepartures {
                exploration_decay: Some(0.5),
                ..Default::default()
            },
            ..Default::default()
        })
        .unwrap();
        assert!(fine[0].command.contains(" --exploration-decay 0.5 "));
    }

    #[test]
    fn the_wide_domain_departures_are_checked_when_the_plan_is_made() {
        let out = Path::new("runs/x");
        let plan = |d: DrivingDepartures| {
            paper_with(
                out,
                Size::Full,
                &Passthrough::default(),
                &PaperOptions {
                    driving: d,
                    ..Default::default()
                },
            )
        };
        let widths = |w: Vec<f64>| DrivingDepartures {
            ic_half_widths: Some(w),
            ..Default::default()
        };
        for (bad, names) in [
            (widths(vec![]), "--paper-driving-ic-half-widths"),
            (
                widths(vec![50.0, f64::NAN]),
                "--paper-driving-ic-half-widths 50,NaN",
            ),
            (widths(vec![-1.0]), "--paper-driving-ic-half-widths -1"),
            (widths(vec![50.0, 101.0]), "--domain-half-width"),
            (
                DrivingDepartures {
                    horizon: Some(0),
                    ..Default::default()
                },
                "--paper-driving-horizon",
            ),
        ] {
            let e = format!("{:#}", plan(bad).unwrap_err());
            assert!(e.contains(names), "{e}");
        }
        // The training stage takes them; the evaluations keep the validation protocol.
        let wide = plan(DrivingDepartures {
            ic_half_widths: Some(vec![50.0, 100.0]),
            horizon: Some(4000),
            ..Default::default()
        })
        .unwrap();
        match &wide[0].task {
            Task::Driving(a) => {
                assert_eq!(a.initial_half_widths().unwrap(), [50.0, 100.0]);
                assert_eq!(a.horizon, 4000);
            }
            _ => panic!("the paper recipe's first stage trains the driver"),
        }
        // Quick plumbing runs keep their short horizon.
        let quick = paper_with(
            out,
            Size::Quick,
            &Passthrough::default(),
            &PaperOptions {
                driving: DrivingDepartures {
                    horizon: Some(4000),
                    ..Default::default()
                },
                ..Default::default()
            },
        )
        .unwrap();
        match &quick[0].task {
            Task::Driving(a) => assert_eq!(a.horizon, 300),
            _ => panic!("the paper recipe's first stage trains the driver"),
        }
    }

    #[test]
    fn the_cooperative_departures_reach_the_2h5t_stage_and_are_checked_when_the_plan_is_made() {
        let out = Path::new("runs/x");
        let plan = |size: Size, c: CooperativeDepartures, driver: Option<PathBuf>| {
            paper_with(
                out,
                size,
                &Passthrough::default(),
                &PaperOptions {
                    cooperative: c,
                    driver,
                    ..Default::default()
                },
            )
        };
        let kept = CooperativeDepartures {
            eval_every: Some(250),
            eval_episodes: Some(100),
            keep: Some(EvalKeep::MostCooperative),
            episodes: Some(20_000),
        };
        let shipped = Some(PathBuf::from(
            "crates/shepherd-policy/pretrained/driving.safetensors",
        ));
        // Also under a given driver (the departures are the 2h5t stage's, not the driver's).
        for driver in [None, shipped] {
            let stages = plan(Size::Full, kept.clone(), driver).unwrap();
            match &stages[2].task {
                Task::Selection(a) => {
                    assert_eq!(
                        (a.eval_every, a.eval_episodes, a.eval_keep, a.episodes),
                        (250, 100, EvalKeep::MostCooperative, 20_000)
                    );
                    assert_eq!(a.eval_keep_min_success, 1.0);
                }
                _ => panic!("the paper recipe's third stage trains the 2h5t network"),
            }
            // The 1h5t stage is the paper's.
            match &stages[1].task {
                Task::Selection(a) => assert_eq!((a.eval_every, a.episodes), (0, 20_000)),
                _ => panic!("the paper recipe's second stage trains the 1h5t network"),
            }
        }
        // A quick plumbing run keeps its 4 episodes.
        let quick = plan(Size::Quick, kept, None).unwrap();
        assert!(
            quick[2].command.contains(" --episodes 4 "),
            "{}",
            quick[2].command
        );
        for (bad, names) in [
            (
                CooperativeDepartures {
                    eval_every: Some(0),
                    ..Default::default()
                },
                "--paper-cooperative-eval-every",
            ),
            (
                CooperativeDepartures {
                    eval_episodes: Some(100),
                    ..Default::default()
                },
                "--paper-cooperative-eval-every too",
            ),
            (
                CooperativeDepartures {
                    eval_every: Some(250),
                    eval_episodes: Some(0),
                    ..Default::default()
                },
                "--paper-cooperative-eval-episodes",
            ),
            (
                CooperativeDepartures {
                    episodes: Some(0),
                    ..Default::default()
                },
                "--paper-cooperative-episodes",
            ),
        ] {
            let e = format!("{:#}", plan(Size::Full, bad, None).unwrap_err());
            assert!(e.contains(names), "{e}");
        }
    }

    #[test]
    fn a_seed_offset_moves_every_training_seed_and_nothing_else() {
        let out = Path::new("runs/x");
        for recipe in ["shipped", "paper"] {
            let build = || match recipe {
                "shipped" => shipped(out, Size::Full, &Passthrough::default()).unwrap(),
                _ => paper(out, Size::Full, &Passthrough::default()).unwrap(),
            };
            let base = build();
            let mut moved = build();
            shift_training_seeds(&mut moved, 7).unwrap();
            let mut trainers = 0;
            for (a, b) in base.iter().zip(&moved) {
                match (training_seed(&a.task), training_seed(&b.task)) {
                    (Some(x), Some(y)) => {
                        trainers += 1;
                        assert_eq!(y, x + 7, "{}", a.name);
                        assert_eq!(
                            b.command,
                            a.command
                                .replace(&format!("--seed {x} "), &format!("--seed {y} ")),
                            "{}",
                            a.name
                        );
                        // The command line still parses to the task it reports.
                        let argv: Vec<&str> = b.command.split(' ').collect();
                        let seed_of = |v: &[&str]| {
                            v.iter()
                                .position(|w| *w == "--seed")
                                .map(|i| v[i + 1].to_string())
                        };
                        assert_eq!(seed_of(&argv), Some(y.to_string()));
                    }
                    (None, None) => assert_eq!(a.command, b.command, "{}", a.name),
                    _ => unreachable!(),
                }
            }
            assert!(trainers >= 3, "{recipe}: {trainers}");
            let mut zero = build();
            shift_training_seeds(&mut zero, 0).unwrap();
            assert_eq!(commands(&zero), commands(&base));
            // An overflow is an error and changes nothing (the paper's seeds are all 0, so
            // they are moved to 1 first).
            let mut big = build();
            shift_training_seeds(&mut big, 1).unwrap();
            let before = commands(&big);
            assert!(shift_training_seeds(&mut big, u64::MAX).is_err());
            assert_eq!(commands(&big), before);
        }
    }

    #[test]
    fn the_paper_recipe_learns_once_per_decision_unless_told_per_transition() {
        let out = Path::new("runs/x");
        let extra = Passthrough::default();
        let train_freq = |stages: &[Stage], name: &str| selection_stage(stages, name).1.train_freq;
        let default = paper(out, Size::Full, &extra).unwrap();
        let decision = paper_with(out, Size::Full, &extra, &PaperOptions::default()).unwrap();
        assert_eq!(commands(&default), commands(&decision));
        let transition = paper_with(
            out,
            Size::Full,
            &extra,
            &PaperOptions {
                gradient_step_per: GradientStepPer::Transition,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(train_freq(&decision, "cooperative"), 2);
        assert_eq!(train_freq(&transition, "cooperative"), 1);
        assert_eq!(train_freq(&decision, "selection"), 1);
        // Only the cooperative stage differs.
        let differ: Vec<&str> = decision
            .iter()
            .zip(&transition)
            .filter(|(a, b)| a.command != b.command)
            .map(|(a, _)| a.name.as_str())
            .collect();
        assert_eq!(differ, ["cooperative"]);
    }

    #[test]
    fn the_default_options_are_the_shipped_recipe() {
        let out = Path::new("runs/x");
        let extra = Passthrough::default();
        let a = shipped(out, Size::Full, &extra).unwrap();
        let b = shipped_with(out, Size::Full, &extra, &ShippedOptions::default()).unwrap();
        assert_eq!(commands(&a), commands(&b));
        let (needs, driver) = driver_of(&a, "selection");
        assert_eq!(needs, ["driving"]);
        assert_eq!(driver, out.join("driving").join("driving.safetensors"));
    }

    #[test]
    fn stage2_trains_selection_and_the_first_cooperative_stages_under_driving_stage_2() {
        let out = Path::new("runs/x");
        let stages = quick_under(SelectionDriver::Stage2);
        for (name, driver) in [
            ("selection", "driving-2"),
            ("cooperative-base", "driving-2"),
            ("cooperative-shaped", "driving-2"),
            ("cooperative-ft1", "driving"),
            ("cooperative-ft2", "driving"),
        ] {
            let (needs, d) = driver_of(&stages, name);
            assert!(needs.iter().any(|n| n == driver), "{name}: {needs:?}");
            assert_eq!(d, out.join(driver).join("driving.safetensors"), "{name}");
        }
    }

    #[test]
    fn the_chosen_driver_trains_selection_and_the_first_cooperative_stages() {
        let out = Path::new("runs/x");
        let stages = quick_under(SelectionDriver::Chosen);
        let chosen = out.join("driving").join("driving.safetensors");
        for name in [
            "selection",
            "cooperative-base",
            "cooperative-shaped",
            "cooperative-ft1",
            "cooperative-ft2",
        ] {
            let (needs, driver) = driver_of(&stages, name);
            assert!(needs.iter().any(|n| n == "driving"), "{name}: {needs:?}");
            assert_eq!(driver, chosen, "{name}");
        }
        // Nothing else differs from stage 2's recipe.
        let stage2 = quick_under(SelectionDriver::Stage2);
        let differ: Vec<&str> = stages
            .iter()
            .zip(&stage2)
            .filter(|(a, b)| a.command != b.command || a.needs != b.needs)
            .map(|(a, _)| a.name.as_str())
            .collect();
        assert_eq!(
            differ,
            ["selection", "cooperative-base", "cooperative-shaped"]
        );
    }

    #[test]
    fn polish_rounds_refine_the_first_choice_and_select_among_it_and_their_means() {
        let out = Path::new("runs/x");
        let plan = |driving_polish| {
            let options = ShippedOptions {
                length: Length::Fast,
                driving_polish,
                ..Default::default()
            };
            shipped_with(out, Size::Full, &Passthrough::default(), &options)
        };
        let (plain, polished) = (plan(0).unwrap(), plan(2).unwrap());
        // No rounds: the first choice is the recipe's driver, `driving`, and nothing is added.
        assert!(plain.iter().any(|s| s.name == "driving"));
        assert!(
            !plain
                .iter()
                .any(|s| s.name == "driving-first" || s.name.starts_with("driving-polish-"))
        );
        let names: Vec<&str> = polished.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names[..11],
            [
                "driving-1",
                "driving-2",
                "driving-refine",
                "driving-mid",
                "driving-late",
                "driving-first",
                "driving-polish-1",
                "driving-polish-1-mean",
                "driving-polish-2",
                "driving-polish-2-mean",
                "driving",
            ]
        );
        // Every other stage is the plain recipe's, the first choice renamed.
        let first = out.join("driving-first").join("driving.safetensors");
        let rest: Vec<&Stage> = polished
            .iter()
            .filter(|s| !s.name.starts_with("driving-polish-") && s.name != "driving")
            .collect();
        assert_eq!(rest.len(), plain.len());
        for (a, b) in rest.iter().zip(&plain) {
            if a.name == "driving-first" {
                assert_eq!(b.name, "driving");
                assert_eq!(a.needs, b.needs);
                let w = b
                    .command
                    .replace("runs/x/driving/", "runs/x/driving-first/");
                assert_eq!(a.command, w);
            } else {
                assert_eq!(
                    (&a.name, &a.command, &a.needs),
                    (&b.name, &b.command, &b.needs)
                );
            }
        }
        let last = polished.iter().find(|s| s.name == "driving").unwrap();
        let Task::Select(sel) = &last.task else {
            panic!("driving is not select_driver")
        };
        let means: Vec<PathBuf> = (1..=2)
            .map(|k| {
                out.join(format!("driving-polish-{k}-mean"))
                    .join("driving.safetensors")
            })
            .collect();
        assert_eq!(sel.candidates, [vec![first.clone()], means].concat());
        assert_eq!(sel.out, out.join("driving").join("driving.safetensors"));
        assert_eq!(
            last.needs,
            [
                "driving-first",
                "driving-polish-1-mean",
                "driving-polish-2-mean"
            ]
        );
        // Each round is the refinement's run from the first choice, its own seed, one core.
        let driving = |st: &Stage| match &st.task {
            Task::Driving(d) => serde_json::to_value(d).unwrap(),
            _ => panic!("{} is not train_driving", st.name),
        };
        let refine = driving(
            polished
                .iter()
                .find(|s| s.name == "driving-refine")
                .unwrap(),
        );
        for k in 1..=2u64 {
            let run = polished
                .iter()
                .find(|s| s.name == format!("driving-polish-{k}"))
                .unwrap();
            assert_eq!(run.needs, ["driving-first"]);
            let mut want = refine.clone();
            want["seed"] = (k - 1).into();
            want["init"] = first.display().to_string().into();
            want["eval_threads"] = 1.into();
            want["step_threads"] = 1.into();
            want["out"] = out.join(&run.name).display().to_string().into();
            assert_eq!(driving(run), want, "{}", run.name);
            let mean = polished
                .iter()
                .find(|s| s.name == format!("{}-mean", run.name))
                .unwrap();
            let Task::Average(avg) = &mean.task else {
                panic!("{} is not an average", mean.name)
            };
            let ckpts: Vec<PathBuf> = (100..=300)
                .step_by(10)
                .map(|e| {
                    out.join(&run.name)
                        .join(format!("driving-ep{e}.safetensors"))
                })
                .collect();
            assert_eq!(avg.inputs, ckpts);
        }
        // Absurd counts are refused, naming the field.
        let e = plan(MAX_DRIVING_POLISH + 1).unwrap_err().to_string();
        assert!(e.contains("driving_polish (--driving-polish) 65"), "{e}");
        assert!(plan(MAX_DRIVING_POLISH).is_ok());
    }

    #[test]
    fn the_fast_recipe_shortens_the_selection_stage_and_the_fine_tunes_and_skips_unread_evaluations()
     {
        let out = Path::new("runs/x");
        let plan = |length| {
            let options = ShippedOptions {
                length,
                ..Default::default()
            };
            shipped_with(out, Size::Full, &Passthrough::default(), &options).unwrap()
        };
        let (full, fast) = (plan(Length::Full), plan(Length::Fast));
        let default = shipped(out, Size::Full, &Passthrough::default()).unwrap();
        assert_eq!(commands(&full), commands(&default));
        assert_eq!(full.len(), fast.len());
        let differ: Vec<&str> = full
            .iter()
            .zip(&fast)
            .filter(|(a, b)| a.command != b.command || a.needs != b.needs)
            .map(|(a, _)| a.name.as_str())
            .collect();
        assert_eq!(
            differ,
            [
                "selection",
                "cooperative-shaped",
                "cooperative-ft1",
                "cooperative-ft2",
                "cooperative"
            ]
        );
        let episodes = |stages: &[Stage], name: &str| selection_stage(stages, name).1.episodes;
        assert_eq!(episodes(&full, "selection"), 15_000);
        assert_eq!(episodes(&fast, "selection"), 10_000);
        for ft in ["cooperative-ft1", "cooperative-ft2"] {
            assert_eq!(episodes(&full, ft), 3000);
            assert_eq!(episodes(&fast, ft), 2000);
        }
        // The stages whose checkpoints are averaged keep them every 200 episodes, evaluated
        // (shipped) or not (fast); the shaped stage is otherwise the same.
        for name in ["cooperative-shaped", "cooperative-ft1", "cooperative-ft2"] {
            let (a, b) = (
                selection_stage(&full, name).1,
                selection_stage(&fast, name).1,
            );
            assert!(
                a.save_every_eval && a.eval_every == 200 && a.save_every == 0,
                "{name}"
            );
            assert!(
                !b.save_every_eval && b.eval_every == 0 && b.save_every == 200,
                "{name}"
            );
        }
        let shaped = |stages: &[Stage]| {
            let a = selection_stage(stages, "cooperative-shaped").1;
            (a.episodes, a.seed, a.init.clone(), a.driver.clone())
        };
        assert_eq!(shaped(&full), shaped(&fast));
        // The mean: the shaped stage's 11 checkpoints and episodes 1000-2000 of each fine-tune,
        // every one a checkpoint that its stage writes (every 200 episodes).
        let mean = |stages: &[Stage]| match &stages
            .iter()
            .find(|s| s.name == "cooperative")
            .unwrap()
            .task
        {
            Task::Average(a) => a.inputs.clone(),
            _ => panic!("cooperative is not an average"),
        };
        assert_eq!(mean(&full).len(), 33);
        let fast_mean = mean(&fast);
        assert_eq!(fast_mean.len(), 23);
        for ft in ["cooperative-ft1", "cooperative-ft2"] {
            let eps: Vec<String> = fast_mean
                .iter()
                .filter(|f| f.starts_with(out.join(ft)))
                .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
                .collect();
            let want: Vec<String> = (1000..=2000)
                .step_by(200)
                .map(|e| format!("cooperative-ep{e}.safetensors"))
                .collect();
            assert_eq!(eps, want, "{ft}");
        }
    }
}
