//! Herdability sweeps: any sharding merges into the unsharded result (wall times aside), a killed
//! run resumes from its unit files, and cells a policy cannot run are marked, not run.
use shepherd_rl::herdability::{GridConfig, Shard, merge, run_shard};

fn small_grid() -> GridConfig {
    GridConfig {
        policies: vec!["learned".into(), "p2p".into(), "voronoi".into()],
        herders: vec![1, 2, 3],
        targets: vec![2, 5, 7],
        episodes: 5,
        chunk: 2,
        horizon: 1500,
        ..GridConfig::default()
    }
}

#[test]
fn any_sharding_merges_into_the_unsharded_result() {
    let grid = small_grid();
    let whole = merge(&[run_shard(&grid, Shard::WHOLE, None, |_| {}).unwrap()]).unwrap();
    let json =
        |c: &shepherd_rl::herdability::Charts| serde_json::to_vec(&c.without_wall_times()).unwrap();
    for of in [2u64, 3, 7] {
        // Shards in reverse order: the merge does not depend on the order of its inputs.
        let parts: Vec<_> = (1..=of)
            .rev()
            .map(|k| run_shard(&grid, Shard::new(k, of).unwrap(), None, |_| {}).unwrap())
            .collect();
        assert_eq!(json(&merge(&parts).unwrap()), json(&whole), "{of} shards");
    }
    // The learned pair in lockstep (the default) and one episode at a time: the same cells.
    let one_at_a_time = GridConfig {
        lanes: 0,
        ..grid.clone()
    };
    let single = merge(&[run_shard(&one_at_a_time, Shard::WHOLE, None, |_| {}).unwrap()]).unwrap();
    let cells = |c: &shepherd_rl::herdability::Charts| {
        serde_json::to_vec(&c.without_wall_times().cells).unwrap()
    };
    assert_eq!(cells(&single), cells(&whole), "lockstep changed a cell");
    // The learned pair cannot run with fewer targets than its network senses (m̂ = 5).
    let na = whole.cell("learned", 2, 2).unwrap();
    assert!(na.not_applicable.is_some() && na.episodes == 0);
    let ok = whole.cell("learned", 2, 5).unwrap();
    assert_eq!((ok.not_applicable.as_ref(), ok.episodes), (None, 5));
    assert!(
        whole
            .cells
            .iter()
            .all(|c| c.success_rate.is_none_or(|s| (0.0..=1.0).contains(&s)))
    );
}

#[test]
fn a_missing_shard_is_refused() {
    let grid = GridConfig {
        policies: vec!["p2p".into()],
        ..small_grid()
    };
    let part = run_shard(&grid, Shard::new(1, 2).unwrap(), None, |_| {}).unwrap();
    let e = merge(std::slice::from_ref(&part)).unwrap_err().to_string();
    assert!(e.contains("episodes"), "{e}");
    let e = merge(&[part.clone(), part]).unwrap_err().to_string();
    assert!(e.contains("twice"), "{e}");
}

#[test]
fn a_partial_run_resumes_from_its_unit_files() {
    let grid = GridConfig {
        policies: vec!["p2p".into()],
        ..small_grid()
    };
    let dir = std::env::temp_dir().join(format!("herd-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let first = run_shard(&grid, Shard::WHOLE, Some(&dir), |_| {}).unwrap();
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), grid.units().unwrap().len());
    // As if killed: half the units never finished (and a torn temporary file is left behind).
    for f in files.iter().step_by(2) {
        std::fs::remove_file(f).unwrap();
    }
    std::fs::write(dir.join(".p2p_n1_m2_e0-2.json.tmp-1-0"), b"{\"grid\":").unwrap();
    let ran = std::sync::atomic::AtomicU64::new(0);
    let second = run_shard(&grid, Shard::WHOLE, Some(&dir), |k| {
        ran.fetch_add(k, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(
        merge(&[first]).unwrap().without_wall_times(),
        merge(&[second]).unwrap().without_wall_times()
    );
    // A grown grid reuses the unit files of the cells it shares (shown by tampering with one).
    let f = dir.join("p2p_n2_m5_e0-2.json");
    let text = std::fs::read_to_string(&f).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for e in v["episodes"].as_array_mut().unwrap() {
        e["steps"] = serde_json::json!(123_456);
    }
    std::fs::write(&f, serde_json::to_vec(&v).unwrap()).unwrap();
    let grown = GridConfig {
        herders: vec![1, 2, 3, 4],
        ..grid.clone()
    };
    let c = merge(&[run_shard(&grown, Shard::WHOLE, Some(&dir), |_| {}).unwrap()]).unwrap();
    let cell = c.cell("p2p", 2, 5).unwrap();
    assert!(cell.mean_steps.unwrap() > 40_000.0, "{cell:?}");
    assert_eq!(c.cell("p2p", 4, 7).unwrap().episodes, 5);
    std::fs::remove_file(&f).unwrap();
    // A unit file of another seed is not reused.
    let other = GridConfig {
        seed: 1,
        ..grid.clone()
    };
    let third = run_shard(&other, Shard::WHOLE, Some(&dir), |_| {}).unwrap();
    assert_ne!(
        merge(&[third]).unwrap().without_wall_times().cells,
        merge(&[run_shard(&grid, Shard::WHOLE, None, |_| {}).unwrap()])
            .unwrap()
            .without_wall_times()
            .cells
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_settings_name_the_field() {
    let bad = |g: GridConfig| {
        run_shard(&g, Shard::WHOLE, None, |_| {})
            .unwrap_err()
            .to_string()
    };
    assert!(
        bad(GridConfig {
            herders: vec![],
            ..small_grid()
        })
        .contains("herders")
    );
    assert!(
        bad(GridConfig {
            targets: vec![0],
            ..small_grid()
        })
        .contains("targets")
    );
    assert!(
        bad(GridConfig {
            episodes: 0,
            ..small_grid()
        })
        .contains("episodes")
    );
    assert!(
        bad(GridConfig {
            policies: vec!["nope".into()],
            ..small_grid()
        })
        .contains("nope")
    );
    assert!(
        Shard::parse("3/2").is_err() && Shard::parse("0/2").is_err() && Shard::parse("x").is_err()
    );
    assert_eq!(Shard::parse("2/4").unwrap(), Shard::new(2, 4).unwrap());
}

#[test]
fn the_fast_engine_never_reuses_exact_units() {
    let exact = GridConfig {
        policies: vec!["p2p".into()],
        ..small_grid()
    };
    let fast = GridConfig {
        engine: shepherd_rl::sim::Engine::Fast,
        ..exact.clone()
    };
    let dir = std::env::temp_dir().join(format!("herd-engines-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    run_shard(&exact, Shard::WHOLE, Some(&dir), |_| {}).unwrap();
    let with_units = run_shard(&fast, Shard::WHOLE, Some(&dir), |_| {}).unwrap();
    // Each engine has its own unit files, and the fast sweep ran its own episodes.
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        2 * exact.units().unwrap().len()
    );
    let alone = run_shard(&fast, Shard::WHOLE, None, |_| {}).unwrap();
    let json =
        |c: &shepherd_rl::herdability::Charts| serde_json::to_vec(&c.without_wall_times()).unwrap();
    assert_eq!(
        json(&merge(&[with_units]).unwrap()),
        json(&merge(&[alone]).unwrap())
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
