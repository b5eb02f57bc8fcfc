//! `training::imitation`: DAgger imitation of a local rule is deterministic whatever the thread
//! count, learns the rule well above chance, and refuses bad configs by field name.
use shepherd_rl::env::{Scenario, Sensing, TargetOrder};
use shepherd_rl::policy::pretrained;
use shepherd_rl::training::imitation::{ImitationConfig, ImitationScenario, imitate};

fn tiny(threads: usize) -> ImitationConfig {
    let mut env = Scenario::Large10h100t.config();
    env.herders = 3;
    env.targets = 12;
    env.horizon = 400;
    env.sensing = Sensing::NearestOwnOutsideGoal;
    env.target_order = TargetOrder::FarthestFromGoalFirst;
    env.set_disc_radius(20.0);
    ImitationConfig {
        scenarios: vec![ImitationScenario {
            env,
            episodes_per_round: 3,
            record_every: 2,
            teacher: None,
        }],
        rounds: 2,
        epochs: 6,
        batch_size: 64,
        hidden: vec![32],
        threads,
        ..Default::default()
    }
}

#[test]
fn imitation_is_deterministic_across_threads_and_learns_the_rule() {
    let driver = pretrained::driver().expect("the shipped driving network");
    let mut reports = Vec::new();
    let one = imitate(&tiny(1), &driver, |r, _| {
        reports.push(r.clone());
        Ok(true)
    })
    .unwrap();
    let two = imitate(&tiny(2), &driver, |_, _| Ok(true)).unwrap();
    assert_eq!(one, two, "the network depends on the thread count");
    assert_eq!(reports.len(), 2);
    assert!(reports[0].agreement.is_none() && reports[1].agreement.is_some());
    assert!(reports[1].total > reports[0].total);
    // Chance over 5 sensed targets is at most 1/2 here (the teacher's pick is most often the
    // first listed own target); a network that learned nothing stays near it.
    let acc = reports[1].train_accuracy;
    assert!(acc > 0.8, "train accuracy {acc}");
    assert_eq!(one.shape(), vec![14, 32, 5]);
}

#[test]
fn imitation_refuses_bad_configs_by_field() {
    let driver = pretrained::driver().expect("the shipped driving network");
    let cases: Vec<(&str, ImitationConfig)> = vec![
        (
            "learning_rate",
            ImitationConfig {
                learning_rate: f64::NAN,
                ..tiny(1)
            },
        ),
        (
            "rounds",
            ImitationConfig {
                rounds: 0,
                ..tiny(1)
            },
        ),
        (
            "input_scale",
            ImitationConfig {
                input_scale: -1.0,
                ..tiny(1)
            },
        ),
        (
            "teacher",
            ImitationConfig {
                teacher: "nobody".into(),
                ..tiny(1)
            },
        ),
        (
            "scenarios",
            ImitationConfig {
                scenarios: vec![],
                ..tiny(1)
            },
        ),
        ("scenarios[0].teacher", {
            let mut c = tiny(1);
            c.scenarios[0].teacher = Some("/nonexistent/teacher.safetensors".into());
            c
        }),
    ];
    for (field, cfg) in cases {
        let e = imitate(&cfg, &driver, |_, _| Ok(true))
            .unwrap_err()
            .to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
}

/// A network teacher on one scenario: the student copies the shipped cooperative network at
/// 2h5t (its own sensing and order) while the rule teaches the other scenario.
#[test]
fn a_network_teacher_is_imitated_on_its_scenario() {
    let driver = pretrained::driver().expect("the shipped driving network");
    let mut cfg = tiny(1);
    let mut env = Scenario::Cooperative2h5t.config();
    env.horizon = 300;
    cfg.scenarios.push(ImitationScenario {
        env,
        episodes_per_round: 2,
        record_every: 1,
        teacher: Some("learned".into()),
    });
    cfg.hidden = vec![64];
    cfg.epochs = 20;
    let mut reports = Vec::new();
    imitate(&cfg, &driver, |r, _| {
        reports.push(r.clone());
        Ok(true)
    })
    .unwrap();
    assert_eq!(reports[0].episode_steps.len(), 2);
    assert!(reports[1].train_accuracy > 0.7, "{:?}", reports[1]);
}
