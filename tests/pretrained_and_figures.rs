//! Workspace-level checks: shipped networks load with the documented shapes and carry complete
//! sidecars; the figure helpers write SVG and PNG.
use shepherd_rl::plot::{BLUE, Figure, Series, moving_average};
use shepherd_rl::policy::pretrained;

/// A shipped network by its `pretrained::available()` name.
fn load(name: &str) -> Result<shepherd_rl::mlp::PlainMlp, pretrained::PretrainedError> {
    match name {
        "driving" => pretrained::driving_network(),
        "selection" => pretrained::selection_network(),
        "large_scale" => pretrained::large_scale_network(),
        "multiscale" => pretrained::multiscale_network(),
        _ => pretrained::cooperative_network(),
    }
}

#[test]
fn shipped_networks_have_documented_shapes_and_sidecars() {
    let expected = [
        ("driving", vec![6, 128, 64, 25]),
        ("selection", vec![12, 512, 256, 5]),
        ("cooperative", vec![14, 512, 256, 5]),
        ("large_scale", vec![14, 512, 256, 5]),
        ("multiscale", vec![14, 512, 256, 5]),
    ];
    for name in pretrained::available() {
        let net = load(name).unwrap();
        let shape = &expected.iter().find(|(n, _)| *n == name).unwrap().1;
        assert_eq!(&net.shape(), shape, "{name}");
        let sidecar: serde_json::Value =
            serde_json::from_str(pretrained::sidecar(name).unwrap()).unwrap();
        let command = sidecar["provenance"]["command"].as_str().unwrap();
        if name == "large_scale" || name == "multiscale" {
            // Trained by imitation from random initialisation with the shipped driver, whose
            // sidecar it carries in full (and multiscale the cooperative network it imitated
            // at 2h5t).
            assert!(command.contains("imitate"), "{name}: {command}");
            for key in [
                "provenance",
                "seed",
                "episodes",
                "wall_s",
                "config",
                "rounds",
            ] {
                assert!(sidecar.get(key).is_some(), "{name}: sidecar lacks '{key}'");
            }
            assert!(sidecar["sidecars"].get("driving.json").is_some());
            if name == "multiscale" {
                let teacher = &sidecar["sidecars"]["teacher_2h5t.json"];
                assert!(
                    teacher["provenance"]["command"].is_string(),
                    "{name}: teacher sidecar"
                );
            }
            assert!(!sidecar["provenance"]["commit"].as_str().unwrap().is_empty());
            continue;
        }
        let averaged = command.contains("average_networks");
        assert!(averaged || command.contains("train_"), "{name}: {command}");
        for key in [
            "provenance",
            "seed",
            "episodes",
            "wall_s",
            "dqn_config",
            "env_config",
        ] {
            assert!(sidecar.get(key).is_some(), "{name}: sidecar lacks '{key}'");
        }
        if averaged {
            // Per input run, keyed by the run's sidecar, which is stored in full.
            for key in ["seed", "episodes", "dqn_config", "env_config"] {
                let runs = sidecar[key].as_object().unwrap();
                assert!(!runs.is_empty(), "{name}: '{key}' names no run");
                for run in runs.keys() {
                    assert!(sidecar["sidecars"].get(run).is_some(), "{name}: {run}");
                }
            }
            assert!(!sidecar["inputs"].as_array().unwrap().is_empty());
        }
        assert!(!sidecar["provenance"]["commit"].as_str().unwrap().is_empty());
    }
    for missing in [
        "driving",
        "selection",
        "cooperative",
        "large_scale",
        "multiscale",
    ]
    .into_iter()
    .filter(|n| !pretrained::available().contains(n))
    {
        let err = load(missing).unwrap_err();
        assert!(err.to_string().contains(missing));
    }
}

#[test]
fn moving_average_is_trailing_mean() {
    assert_eq!(
        moving_average(&[1.0, 3.0, 5.0, 7.0], 2),
        vec![1.0, 2.0, 4.0, 6.0]
    );
    assert_eq!(moving_average(&[], 5), Vec::<f64>::new());
}

#[test]
fn figures_are_written_as_svg_and_png() {
    let dir = std::env::temp_dir().join(format!("shepherd-fig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fig =
        Figure::new("t", "x", "y").with(Series::line("a", vec![(0.0, 1.0), (1.0, 2.0)], BLUE));
    match fig.save(dir.join("f")) {
        Ok(files) => {
            assert_eq!(files.len(), 2);
            for f in files {
                assert!(
                    std::fs::metadata(&f).unwrap().len() > 100,
                    "{}",
                    f.display()
                );
            }
        }
        Err(shepherd_rl::plot::PlotError::NoFont) => {
            eprintln!("skipped: no TrueType font on this machine")
        }
        Err(e) => panic!("{e}"),
    }
    assert!(matches!(
        Figure::new("empty", "x", "y").save(dir.join("e")),
        Err(shepherd_rl::plot::PlotError::Empty(_)) | Err(shepherd_rl::plot::PlotError::NoFont)
    ));
    std::fs::remove_dir_all(&dir).ok();
}
