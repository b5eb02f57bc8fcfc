//! The selection trainer's `--init` and `--obs-scale`: a network loaded with `--init` and exported
//! without any gradient step is the same network (the input scale is folded out and back in).
use clap::Parser;
use shepherd_rl::env::plain_mlp::PlainMlp;
use shepherd_rl::training::{SelectionArgs, safetensors_bytes, train_selection};

fn run(dir: &std::path::Path, init: &std::path::Path, obs_scale: &str) -> PlainMlp {
    let args = SelectionArgs::parse_from([
        "train_selection",
        "--herders",
        "2",
        "--episodes",
        "1",
        "--horizon",
        "200",
        "--nw",
        "20",
        "--learning-starts",
        "50000",
        "--eval-every",
        "0",
        "--robust-training",
        "0.1",
        "--obs-scale",
        obs_scale,
        "--init",
        init.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    let run = train_selection(&args, driver).unwrap();
    PlainMlp::from_safetensors_file(&run.files[0]).unwrap()
}

#[test]
fn init_then_export_without_training_returns_the_same_network() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-init-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    std::fs::create_dir_all(&tmp).unwrap();
    let init = PlainMlp::seeded_uniform(&[14, 512, 256, 5], 11).unwrap();
    let init_path = tmp.join("init.safetensors");
    std::fs::write(&init_path, safetensors_bytes(&init).unwrap()).unwrap();

    // Scale 1: loaded and written back bit for bit.
    assert_eq!(run(&tmp.join("raw"), &init_path, "1"), init);
    // Scale 0.02: unfolded on load, folded on export — the same function up to rounding.
    let scaled = run(&tmp.join("scaled"), &init_path, "0.02");
    let x: Vec<f32> = (0..14).map(|i| (i as f32 - 7.0) * 6.5).collect();
    let (a, b) = (scaled.forward(&x).unwrap(), init.forward(&x).unwrap());
    for (p, q) in a.iter().zip(&b) {
        assert!((p - q).abs() <= 1e-4 * q.abs().max(1.0), "{a:?} vs {b:?}");
    }
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn a_non_empty_out_is_refused_unless_forced() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-refuse-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::write(tmp.join("episodes.csv"), "an earlier run\n").unwrap();
    let args = |force: bool| {
        let mut a = vec!["train_selection", "--episodes", "1", "--horizon", "50"];
        a.extend(["--learning-starts", "50000", "--eval-every", "0"]);
        a.extend(["--out", tmp.to_str().unwrap()]);
        if force {
            a.push("--force");
        }
        SelectionArgs::parse_from(a)
    };
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    let e = train_selection(&args(false), driver.clone())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not empty") && e.contains("episodes.csv"), "{e}");
    assert_eq!(
        std::fs::read_to_string(tmp.join("episodes.csv")).unwrap(),
        "an earlier run\n"
    );
    // --force gets past the check (one short episode, then its files).
    train_selection(&args(true), driver).unwrap();
    std::fs::remove_dir_all(&tmp).ok();
}

/// `--behaviour-init-episodes`: refused without `--init`; with ε = 0 and no gradient step the
/// frozen behaviour is the agent's own greedy policy, so the episodes are the same as without it.
#[test]
fn frozen_behaviour_with_no_learning_is_the_agents_own_policy() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-behaviour-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    std::fs::create_dir_all(&tmp).unwrap();
    let init = PlainMlp::seeded_uniform(&[14, 512, 256, 5], 5).unwrap();
    let init_path = tmp.join("init.safetensors");
    std::fs::write(&init_path, safetensors_bytes(&init).unwrap()).unwrap();
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    let args = |out: &str, frozen: bool, with_init: bool| {
        let mut a = vec!["train_cooperative", "--herders", "2", "--episodes", "2"];
        a.extend(["--horizon", "300", "--nw", "10"]);
        a.extend(["--learning-starts", "50000"]);
        a.extend(["--eval-every", "0", "--exploration-initial", "0"]);
        a.extend(["--exploration-final", "0"]);
        if with_init {
            a.extend(["--init", init_path.to_str().unwrap()]);
        }
        if frozen {
            a.extend(["--behaviour-init-episodes", "2"]);
        }
        let out = tmp.join(out);
        a.extend(["--out", out.to_str().unwrap()]);
        SelectionArgs::parse_from(a)
    };
    let e = train_selection(&args("no-init", true, false), driver.clone())
        .unwrap_err()
        .to_string();
    assert!(e.contains("--behaviour-init-episodes needs --init"), "{e}");
    // episodes.csv without its wall-clock column.
    let rows = |out: &str| -> Vec<String> {
        std::fs::read_to_string(tmp.join(out).join("episodes.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    train_selection(&args("own", false, true), driver.clone()).unwrap();
    train_selection(&args("frozen", true, true), driver).unwrap();
    assert_eq!(rows("own").len(), 3);
    assert_eq!(rows("own"), rows("frozen"));
    std::fs::remove_dir_all(&tmp).ok();
}

/// `--behaviour-selector`: a heuristic acts instead of the network. With the farthest-from-goal
/// rule, both herders (each sensing all 5 targets) chase the same target at every decision, so
/// every episode's CM is 0, which the network's own behaviour does not give; refused without
/// `--behaviour-init-episodes` and for an unknown name.
#[test]
fn a_heuristic_behaviour_acts_instead_of_the_network() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-rule-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    std::fs::create_dir_all(&tmp).unwrap();
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    let args = |out: &str, extra: &[&str]| {
        let mut a = vec!["train_cooperative", "--herders", "2", "--episodes", "2"];
        a.extend(["--horizon", "300", "--nw", "10"]);
        a.extend(["--learning-starts", "50000"]);
        a.extend(["--eval-every", "0", "--exploration-initial", "0"]);
        a.extend(["--exploration-final", "0"]);
        a.extend(extra);
        let out = tmp.join(out);
        a.extend(["--out", out.to_str().unwrap()]);
        SelectionArgs::parse_from(a)
    };
    let cms = |out: &str| -> Vec<String> {
        std::fs::read_to_string(tmp.join(out).join("episodes.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(5).unwrap().to_string())
            .collect()
    };
    let rule = [
        "--behaviour-init-episodes",
        "2",
        "--behaviour-selector",
        "farthest",
    ];
    train_selection(&args("rule", &rule), driver.clone()).unwrap();
    assert_eq!(cms("rule"), vec!["0.0000", "0.0000"]);
    train_selection(&args("own", &[]), driver.clone()).unwrap();
    assert_ne!(cms("own"), cms("rule"));
    let e = train_selection(&args("alone", &rule[2..]), driver.clone())
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs --behaviour-init-episodes"), "{e}");
    let bad = [
        "--behaviour-init-episodes",
        "2",
        "--behaviour-selector",
        "nosuch",
    ];
    let e = train_selection(&args("bad", &bad), driver)
        .unwrap_err()
        .to_string();
    assert!(e.contains("nosuch"), "{e}");
    std::fs::remove_dir_all(&tmp).ok();
}

/// A few 2-herder episodes of the selection trainer with a random driver, a greedy evaluation
/// every 2 episodes (`eval_episodes` each), and `extra` flags.
fn tiny_two_herder_run(
    out: &std::path::Path,
    episodes: &str,
    eval_episodes: &str,
    extra: &[&str],
) -> shepherd_rl::training::SelectionRun {
    tiny_selection_run("2", out, episodes, eval_episodes, extra)
}

/// [`tiny_two_herder_run`] with `herders` herders (1: the 1h5t selection stage's trainer).
fn tiny_selection_run(
    herders: &str,
    out: &std::path::Path,
    episodes: &str,
    eval_episodes: &str,
    extra: &[&str],
) -> shepherd_rl::training::SelectionRun {
    let mut argv = vec![
        "train_selection",
        "--herders",
        herders,
        "--episodes",
        episodes,
        "--horizon",
        "300",
        "--nw",
        "20",
        "--learning-starts",
        "10",
        "--batch-size",
        "8",
        "--eval-every",
        "2",
        "--eval-episodes",
        eval_episodes,
        "--out",
        out.to_str().unwrap(),
    ];
    argv.extend_from_slice(extra);
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    train_selection(&SelectionArgs::parse_from(argv), driver).unwrap()
}

#[test]
fn greedy_evaluations_in_lockstep_or_on_two_threads_give_the_same_run() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-evlanes-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let run = |lanes: &str, threads: &str| {
        let out = tmp.join(format!("lanes-{lanes}-threads-{threads}"));
        let r = tiny_two_herder_run(
            &out,
            "4",
            "5",
            &["--eval-lanes", lanes, "--eval-threads", threads],
        );
        let net = std::fs::read(&r.files[0]).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
        (net, json["evaluations"].clone())
    };
    let (net0, evals0) = run("0", "1");
    let (net32, evals32) = run("32", "1");
    let (net32t2, evals32t2) = run("32", "2");
    let (net0t2, evals0t2) = run("0", "2");
    assert_eq!(
        evals0, evals32,
        "the same evaluations one at a time and in lockstep"
    );
    assert_eq!(evals32, evals32t2, "the same evaluations on two threads");
    assert_eq!(evals0, evals0t2, "the same evaluations on two threads");
    assert_eq!(evals0.as_array().map(|a| a.len()), Some(2));
    assert_eq!(net0, net32, "the same selected network");
    assert_eq!(net32, net32t2, "the same selected network on two threads");
    assert_eq!(net0, net0t2, "the same selected network on two threads");
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn driving_save_every_eval_keeps_each_evaluated_network() {
    use shepherd_rl::resume::StopSignal;
    use shepherd_rl::training::driving::train_driving;
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-drvsave-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let args = tiny_driving_args(
        &tmp,
        "4",
        &[
            "--eval-every",
            "2",
            "--eval-episodes",
            "3",
            "--save-every-eval",
        ],
    );
    train_driving(&args, &StopSignal::never()).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.join("run.json")).unwrap()).unwrap();
    let best = json["best_eval_episode"].as_u64().unwrap();
    let net = |name: &str| PlainMlp::from_safetensors_file(tmp.join(name)).unwrap();
    // One file per evaluation; the selected network is the one saved at its episode, and the
    // two evaluated networks differ (training happened between them).
    let (ep2, ep4) = (
        net("driving-ep2.safetensors"),
        net("driving-ep4.safetensors"),
    );
    assert_ne!(ep2, ep4);
    assert_eq!(
        net("driving.safetensors"),
        net(&format!("driving-ep{best}.safetensors"))
    );
    assert!(!tmp.join("driving-ep6.safetensors").exists());
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn select_driver_copies_the_candidate_with_fewest_failures() {
    use shepherd_rl::training::select::{SelectDriverArgs, select_driver};
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-select-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    std::fs::create_dir_all(&tmp).unwrap();
    // A random network and the shipped driver: the shipped one fails less and is chosen,
    // whichever comes first.
    let random = tmp.join("random.safetensors");
    let random_net = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 5).unwrap();
    std::fs::write(&random, safetensors_bytes(&random_net).unwrap()).unwrap();
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/shepherd-policy/pretrained/driving.safetensors");
    for order in [[&random, &shipped], [&shipped, &random]] {
        let out = tmp.join("chosen.safetensors");
        let args = SelectDriverArgs::parse_from([
            "select_driver",
            "--episodes",
            "6",
            "--out",
            out.to_str().unwrap(),
            order[0].to_str().unwrap(),
            order[1].to_str().unwrap(),
        ]);
        select_driver(&args).unwrap();
        assert_eq!(
            std::fs::read(&out).unwrap(),
            std::fs::read(&shipped).unwrap()
        );
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.with_extension("json")).unwrap()).unwrap();
        assert_eq!(json["evaluations"].as_array().map(|a| a.len()), Some(2));
        assert_eq!(json["chosen"].as_str(), shipped.to_str());
    }
    std::fs::remove_dir_all(&tmp).ok();
}

/// `train_all` runs cooperative-base for 4000 episodes where the shipped chain ran 10,000, and
/// the 1h5t selection stage for 15,000 where it ran 20,000, on the ground that a shorter run is
/// the longer one's prefix (ε falls per decision, nothing depends on `--episodes`): the same
/// episodes, the same evaluations, the same networks along the way, with one herder and two.
#[test]
fn a_shorter_run_is_the_longer_runs_prefix() {
    for herders in ["1", "2"] {
        shorter_run_is_prefix(herders);
    }
}

fn shorter_run_is_prefix(herders: &str) {
    let tmp = std::env::temp_dir().join(format!(
        "shepherd-rl-prefix-{}-{herders}",
        std::process::id()
    ));
    std::fs::remove_dir_all(&tmp).ok();
    let run = |episodes: &str| {
        let out = tmp.join(format!("episodes-{episodes}"));
        tiny_selection_run(
            herders,
            &out,
            episodes,
            "3",
            &["--save-every-eval", "--name", "cooperative"],
        );
        let csv = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
        // Every column but the last (wall-clock seconds).
        let rows: Vec<String> = csv
            .lines()
            .map(|l| l.rsplit_once(',').map_or(l, |(head, _)| head).to_string())
            .collect();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
        (out, rows, json["evaluations"].clone())
    };
    let (short, short_rows, short_evals) = run("4");
    let (long, long_rows, long_evals) = run("8");
    assert_eq!(short_rows.len(), 5, "a header and 4 episodes");
    assert_eq!(short_rows[..], long_rows[..5], "the same first 4 episodes");
    assert_eq!(long_evals.as_array().map(|a| a.len()), Some(4));
    assert_eq!(
        short_evals.as_array().unwrap()[..],
        long_evals.as_array().unwrap()[..2],
        "the same first two evaluations"
    );
    for ep in [2, 4] {
        let f = format!("cooperative-ep{ep}.safetensors");
        assert_eq!(
            std::fs::read(short.join(&f)).unwrap(),
            std::fs::read(long.join(&f)).unwrap(),
            "the same network after {ep} episodes"
        );
    }
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn driving_evaluations_on_two_threads_give_the_same_run() {
    use shepherd_rl::resume::StopSignal;
    use shepherd_rl::training::driving::train_driving;
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-drvthreads-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let run = |threads: &str| {
        let out = tmp.join(format!("threads-{threads}"));
        let args = tiny_driving_args(
            &out,
            "4",
            &[
                "--eval-every",
                "2",
                "--eval-episodes",
                "6",
                "--eval-threads",
                threads,
            ],
        );
        train_driving(&args, &StopSignal::never()).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
        (
            std::fs::read(out.join("driving.safetensors")).unwrap(),
            json["evaluations"].clone(),
        )
    };
    let (net1, evals1) = run("1");
    let (net2, evals2) = run("2");
    assert_eq!(evals1.as_array().map(|a| a.len()), Some(2), "{evals1}");
    assert_eq!(evals1, evals2, "the same evaluations on two threads");
    assert_eq!(net1, net2, "the same selected network on two threads");
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn a_refused_trainer_leaves_no_empty_out() {
    use shepherd_rl::resume::StopSignal;
    use shepherd_rl::training::driving::{DrivingArgs, train_driving};
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-refused-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let out = tmp.join("never");
    let args = DrivingArgs::parse_from([
        "train_driving",
        "--target-update-interval",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let e = train_driving(&args, &StopSignal::never())
        .unwrap_err()
        .to_string();
    assert!(e.contains("--target-update-interval"), "{e}");
    assert!(!out.exists(), "a refused run removes the --out it created");
    // An --out that existed before is left in place, empty as it was.
    std::fs::create_dir_all(&out).unwrap();
    assert!(train_driving(&args, &StopSignal::never()).is_err());
    assert!(out.is_dir());
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn keep_best_training_average_keeps_the_network_of_the_best_moving_average() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-bestavg-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let argv = |out: &std::path::Path, eval_every: &'static str| {
        vec![
            "train_cooperative".to_string(),
            "--herders".into(),
            "2".into(),
            "--episodes".into(),
            "8".into(),
            "--horizon".into(),
            "300".into(),
            "--nw".into(),
            "20".into(),
            "--learning-starts".into(),
            "10".into(),
            "--batch-size".into(),
            "8".into(),
            "--eval-every".into(),
            eval_every.into(),
            "--keep-best-training-average".into(),
            "3".into(),
            "--out".into(),
            out.to_str().unwrap().to_string(),
        ]
    };
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    let out = tmp.join("run");
    train_selection(&SelectionArgs::parse_from(argv(&out, "0")), driver.clone()).unwrap();
    let best = best_moving_average(&out.join("episodes.csv"), 3, 8);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(
        json["best_eval_episode"].as_u64(),
        Some(best.0 as u64),
        "{json}"
    );
    let kept = json["best_training_average"].as_f64().unwrap();
    // episodes.csv prints the rewards to 3 decimals.
    assert!((kept - best.1).abs() <= 1e-3, "{kept} vs {}", best.1);
    assert!(
        json["selected"]
            .as_str()
            .unwrap()
            .contains("last 3 training episodes")
    );
    assert_eq!(
        std::fs::read(out.join("cooperative.safetensors"))
            .unwrap_or_else(|_| std::fs::read(out.join("selection.safetensors")).unwrap()),
        std::fs::read(out.join("selection-best-so-far.safetensors"))
            .or_else(|_| std::fs::read(out.join("cooperative-best-so-far.safetensors")))
            .unwrap()
    );
    // With evaluations too there would be two rules: refused, naming both flags.
    let e = train_selection(
        &SelectionArgs::parse_from(argv(&tmp.join("two"), "2")),
        driver,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--keep-best-training-average") && e.contains("--eval-every"),
        "{e}"
    );
    assert!(!tmp.join("two").exists());
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn driving_keep_best_training_average_keeps_the_network_of_the_best_moving_average() {
    use shepherd_rl::resume::StopSignal;
    use shepherd_rl::training::driving::train_driving;
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-drvbestavg-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let args = |eval_every: &str, out: &std::path::Path| {
        tiny_driving_args(
            out,
            "6",
            &[
                "--eval-every",
                eval_every,
                "--keep-best-training-average",
                "2",
            ],
        )
    };
    let out = tmp.join("run");
    train_driving(&args("0", &out), &StopSignal::never()).unwrap();
    let best = best_moving_average(&out.join("episodes.csv"), 2, 6);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(
        json["best_eval_episode"].as_u64(),
        Some(best.0 as u64),
        "{json}"
    );
    assert!((json["best_training_average"].as_f64().unwrap() - best.1).abs() <= 1e-2);
    assert_eq!(
        std::fs::read(out.join("driving.safetensors")).unwrap(),
        std::fs::read(out.join("driving-best-so-far.safetensors")).unwrap()
    );
    let e = train_driving(&args("2", &tmp.join("two")), &StopSignal::never())
        .unwrap_err()
        .to_string();
    assert!(e.contains("--keep-best-training-average"), "{e}");
    assert!(!tmp.join("two").exists());
    std::fs::remove_dir_all(&tmp).ok();
}

/// The moving average of the last `w` episodes' cumulative rewards (fewer at the start),
/// recomputed from a run's `episodes.csv` of `episodes` rows: the first episode (1-based) where
/// it is highest, and that mean (the network a `--keep-best-training-average w` run keeps).
fn best_moving_average(csv: &std::path::Path, w: usize, episodes: usize) -> (usize, f64) {
    let csv = std::fs::read_to_string(csv).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "cumulative_reward")
        .unwrap();
    let rewards: Vec<f64> = lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert_eq!(rewards.len(), episodes);
    let mut best = (0usize, f64::NEG_INFINITY);
    for i in 0..rewards.len() {
        let recent = &rewards[(i + 1).saturating_sub(w)..=i];
        let mean = recent.iter().sum::<f64>() / recent.len() as f64;
        if mean > best.1 {
            best = (i + 1, mean);
        }
    }
    best
}

/// A short `train_driving` run's arguments into `out`: `episodes` episodes of 300 steps, learning
/// from the 100th transition in minibatches of 8, no early stop, then `extra`.
fn tiny_driving_args(
    out: &std::path::Path,
    episodes: &str,
    extra: &[&str],
) -> shepherd_rl::training::driving::DrivingArgs {
    let mut argv = vec![
        "train_driving",
        "--episodes",
        episodes,
        "--horizon",
        "300",
        "--learning-starts",
        "100",
        "--batch-size",
        "8",
        "--per-quadrant",
        "0",
    ];
    argv.extend_from_slice(extra);
    argv.extend_from_slice(&["--out", out.to_str().unwrap()]);
    shepherd_rl::training::driving::DrivingArgs::parse_from(argv)
}

#[test]
fn driving_exploration_decay_falls_linearly_per_gradient_step_to_its_floor() {
    use shepherd_rl::resume::StopSignal;
    use shepherd_rl::training::driving::train_driving;
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-drvdecay-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let eps_column = |out: &std::path::Path| -> Vec<f64> {
        let text = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
        text.lines()
            .skip(1)
            .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
            .collect()
    };
    let decayed = tmp.join("decay");
    let args = tiny_driving_args(
        &decayed,
        "3",
        &[
            "--eval-every",
            "0",
            "--exploration-clock",
            "gradient-steps",
            "--exploration-decay",
            "1e-4",
            "--exploration-final",
            "0.05",
        ],
    );
    train_driving(&args, &StopSignal::never()).unwrap();
    let eps = eps_column(&decayed);
    // Learning from the 100th of up to 900 transitions: at most 801 gradient steps, at least
    // one per step after the first episode's 100th (each episode is at least one step).
    assert_eq!(eps.len(), 3);
    assert!(eps[0] < 0.1 && eps[0] >= 0.05, "{eps:?}");
    assert!(
        eps.windows(2).all(|w| w[1] <= w[0]),
        "ε never rises: {eps:?}"
    );
    // Without the flag ε stays the paper's constant 0.1.
    let constant = tmp.join("constant");
    train_driving(
        &tiny_driving_args(&constant, "2", &["--eval-every", "0"]),
        &StopSignal::never(),
    )
    .unwrap();
    assert!(eps_column(&constant).iter().all(|&e| e == 0.1));
    // A floor without a decay is refused at parsing, a decay that is no rate when the run
    // starts, naming the flag, and the refused run leaves no --out.
    assert!(
        shepherd_rl::training::driving::DrivingArgs::try_parse_from([
            "train_driving",
            "--exploration-final",
            "0.02"
        ])
        .is_err()
    );
    let bad = tmp.join("bad");
    let e = train_driving(
        &tiny_driving_args(&bad, "2", &["--exploration-decay", "nan"]),
        &StopSignal::never(),
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("--exploration-decay"), "{e:#}");
    assert!(!bad.exists());
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn eval_keep_most_cooperative_keeps_the_most_cooperative_evaluation_and_resumes_to_the_same_bytes()
{
    use shepherd_rl::resume::StopSignal;
    use shepherd_rl::training::{ResumeOptions, resume_selection, train_selection_until};
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-keepcm-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let argv = |out: &std::path::Path, min_success: &'static str| {
        vec![
            "train_cooperative".to_string(),
            "--herders".into(),
            "2".into(),
            "--name".into(),
            "cooperative".into(),
            "--driver".into(),
            "crates/shepherd-policy/pretrained/driving.safetensors".into(),
            "--episodes".into(),
            "10".into(),
            "--horizon".into(),
            "300".into(),
            "--nw".into(),
            "20".into(),
            "--learning-starts".into(),
            "10".into(),
            "--batch-size".into(),
            "8".into(),
            "--eval-every".into(),
            "2".into(),
            "--eval-episodes".into(),
            "6".into(),
            "--eval-keep".into(),
            "most-cooperative".into(),
            "--eval-keep-min-success".into(),
            min_success.into(),
            "--checkpoint-every".into(),
            "1".into(),
            "--save-every-eval".into(),
            "--out".into(),
            out.to_str().unwrap().to_string(),
        ]
    };
    let driver =
        PlainMlp::from_safetensors_file("crates/shepherd-policy/pretrained/driving.safetensors")
            .unwrap();
    let whole = tmp.join("whole");
    let run = train_selection_until(
        &SelectionArgs::parse_from(argv(&whole, "0")),
        driver.clone(),
        &StopSignal::never(),
    )
    .unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(whole.join("run.json")).unwrap()).unwrap();
    // With a minimum of 0 every evaluation is ranked by its CM (ties: lower τ*, then earlier).
    let evals = json["evaluations"].as_array().unwrap();
    assert_eq!(evals.len(), 5);
    let tau = |e: &serde_json::Value| e[2].as_f64().unwrap_or(f64::INFINITY);
    let mut expected = &evals[0];
    for e in evals {
        let (a, b) = (e[3].as_f64().unwrap(), expected[3].as_f64().unwrap());
        if a > b || (a == b && tau(e) < tau(expected)) {
            expected = e;
        }
    }
    let kept = json["best_eval_episode"].as_u64().unwrap();
    assert_eq!(Some(kept), expected[0].as_u64(), "{json}");
    assert_eq!(json["best_eval_cm"], expected[3], "{json}");
    assert!(
        json["selected"]
            .as_str()
            .unwrap()
            .contains("highest mean CM")
    );
    let bytes = |p: std::path::PathBuf| std::fs::read(p).unwrap();
    assert_eq!(
        bytes(run.files[0].clone()),
        bytes(whole.join(format!("cooperative-ep{kept}.safetensors")))
    );
    // Stopped at some episode after the first evaluations and resumed: the same bytes (the kept
    // network's CM comes back from the evaluation history).
    let cut = tmp.join("cut");
    let stop = StopSignal::never();
    let watcher = {
        let (stop, first) = (stop.clone(), cut.join("cooperative-ep4.safetensors"));
        std::thread::spawn(move || {
            while !first.exists() {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            stop.raise();
        })
    };
    train_selection_until(&SelectionArgs::parse_from(argv(&cut, "0")), driver, &stop).unwrap();
    watcher.join().unwrap();
    let resumed = resume_selection(&cut, &ResumeOptions::default(), &StopSignal::never()).unwrap();
    assert_eq!(bytes(resumed.files[0].clone()), bytes(run.files[0].clone()));
    assert_eq!(
        bytes(cut.join("episodes.csv")).len(),
        bytes(whole.join("episodes.csv")).len()
    );
    // A minimum outside [0, 1], and the rule without evaluations, are refused before --out is made.
    let refused = tmp.join("refused");
    let mut no_evals = argv(&refused, "1");
    let at = no_evals.iter().position(|a| a == "--eval-every").unwrap();
    no_evals[at + 1] = "0".into();
    for (argv, flag) in [
        (argv(&refused, "1.5"), "--eval-keep-min-success"),
        (no_evals, "--eval-every"),
    ] {
        let err = train_selection_until(
            &SelectionArgs::parse_from(argv),
            PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap(),
            &StopSignal::never(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains(flag), "{err}");
        assert!(!refused.exists());
    }
    std::fs::remove_dir_all(&tmp).ok();
}
