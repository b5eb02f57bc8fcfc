//! k-nearest-neighbour sensing against a brute-force sort.

use proptest::prelude::*;
use shepherd_sim::sensing::{
    NearestScratch, PointGrid, nearest_herders, nearest_k, nearest_targets,
};
use shepherd_sim::{State, Vec2};

/// Points on a coarse integer lattice, so exact distance ties are common.
fn lattice_points(max: usize) -> impl Strategy<Value = Vec<Vec2>> {
    prop::collection::vec(
        (-4i32..=4, -4i32..=4).prop_map(|(x, y)| Vec2::new(x as f64, y as f64)),
        0..max,
    )
}

fn brute(from: Vec2, pts: &[Vec2], k: usize, exclude: Option<usize>) -> Vec<usize> {
    let mut c: Vec<(f64, usize)> = pts
        .iter()
        .enumerate()
        .filter(|(i, _)| Some(*i) != exclude)
        .map(|(i, p)| ((p - from).norm_squared(), i))
        .collect();
    c.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
    c.truncate(k);
    c.into_iter().map(|(_, i)| i).collect()
}

proptest! {
    #[test]
    fn nearest_k_is_the_sorted_prefix_with_index_tie_break(
        pts in lattice_points(60), from in (-5i32..=5, -5i32..=5), k in 0usize..70, ex in any::<Option<prop::sample::Index>>(),
    ) {
        let from = Vec2::new(from.0 as f64, from.1 as f64);
        let exclude = ex.map(|i| i.index(pts.len().max(1)));
        let (mut sc, mut out) = (NearestScratch::default(), vec![99]);
        nearest_k(from, &pts, k, exclude, &mut sc, &mut out);
        prop_assert_eq!(&out, &brute(from, &pts, k, exclude));
        // Reusing the scratch gives the same answer.
        nearest_k(from, &pts, k, exclude, &mut sc, &mut out);
        prop_assert_eq!(out, brute(from, &pts, k, exclude));
    }

    #[test]
    fn state_helpers_match_nearest_k(h in lattice_points(8), t in lattice_points(30), k in 0usize..10) {
        let s = State::at_rest(h.clone(), t.clone()).unwrap();
        let (mut sc, mut out) = (NearestScratch::default(), Vec::new());
        for j in 0..h.len() {
            nearest_targets(&s, j, k, &mut sc, &mut out).unwrap();
            prop_assert_eq!(&out, &brute(h[j], &t, k, None));
            nearest_herders(&s, j, k, &mut sc, &mut out).unwrap();
            prop_assert!(!out.contains(&j));
            prop_assert_eq!(&out, &brute(h[j], &h, k, Some(j)));
        }
    }
}

/// Points spread over a wider range (real-valued, with duplicates and lattice ties).
fn spread_points(max: usize) -> impl Strategy<Value = Vec<Vec2>> {
    prop::collection::vec(
        prop_oneof![
            (-40i32..=40, -40i32..=40).prop_map(|(x, y)| Vec2::new(x as f64 * 0.5, y as f64 * 0.5)),
            (-30.0f64..30.0, -30.0f64..30.0).prop_map(|(x, y)| Vec2::new(x, y)),
        ],
        0..max,
    )
}

proptest! {
    #[test]
    fn point_grid_equals_nearest_k(
        pts in spread_points(400),
        queries in prop::collection::vec((-60.0f64..60.0, -60.0f64..60.0), 1..8),
        k in 0usize..20,
        ex in any::<Option<prop::sample::Index>>(),
    ) {
        let mut grid = PointGrid::default();
        grid.build(&pts);
        let exclude = ex.map(|i| i.index(pts.len().max(1)));
        let mut out = vec![7];
        for (x, y) in queries {
            let from = Vec2::new(x, y);
            grid.nearest_k(&pts, from, k, exclude, &mut out);
            prop_assert_eq!(&out, &brute(from, &pts, k, exclude));
        }
    }
}

#[test]
fn point_grid_degenerate_and_non_finite() {
    let mut grid = PointGrid::default();
    let same = vec![Vec2::new(1.0, 1.0); 50];
    grid.build(&same);
    let mut out = Vec::new();
    grid.nearest_k(&same, Vec2::new(100.0, -3.0), 3, Some(0), &mut out);
    assert_eq!(out, vec![1, 2, 3]);
    let line: Vec<Vec2> = (0..300).map(|i| Vec2::new(i as f64, 0.0)).collect();
    grid.build(&line);
    grid.nearest_k(&line, Vec2::new(150.4, 1e6), 4, None, &mut out);
    assert_eq!(out, brute(Vec2::new(150.4, 1e6), &line, 4, None));
    let mut bad = line.clone();
    bad[7] = Vec2::new(f64::NAN, 0.0);
    grid.build(&bad);
    grid.nearest_k(&bad, Vec2::new(7.0, 0.0), 3, None, &mut out);
    let mut want = Vec::new();
    nearest_k(
        Vec2::new(7.0, 0.0),
        &bad,
        3,
        None,
        &mut NearestScratch::default(),
        &mut want,
    );
    assert_eq!(out, want);
    // A grid built for other points answers by brute force.
    grid.nearest_k(&same, Vec2::zeros(), 2, None, &mut out);
    assert_eq!(out, vec![0, 1]);
}
