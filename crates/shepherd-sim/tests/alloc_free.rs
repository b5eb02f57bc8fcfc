//! `Simulator::step` and `step_batch` do not allocate once warm (exact sum and cell list, exact
//! and fast engines).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_sim::{
    Engine, InitialCondition, InteractionEval, ModelParams, Simulator, State, Vec2,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.with(|a| a.set(a.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|a| a.get())
}

#[test]
fn warm_steps_do_not_allocate() {
    let cases = [
        (2, 5, InteractionEval::Exact),
        (100, 2000, InteractionEval::default()),
        (10, 300, InteractionEval::Cutoff { tolerance: 1e-12 }),
    ];
    for (engine, (n, m, ie)) in [Engine::Exact, Engine::Fast]
        .into_iter()
        .flat_map(|e| cases.map(|c| (e, c)))
    {
        let p = ModelParams {
            interaction: ie,
            ..Default::default()
        };
        let mut sim = Simulator::new(p).unwrap().with_engine(engine);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let ic = InitialCondition::validation(p.l);
        let mut s = State::sample(n, m, &ic, &ic, &mut rng).unwrap();
        let u = vec![Vec2::new(1.0, -0.5); n];
        sim.step(&mut s, &u, &mut rng).unwrap(); // warm-up: the cell list sizes its buffers
        let mut f = Vec::with_capacity(m);
        sim.interaction_field(&s.herders, &s.targets, &mut f); // warm-up of its scratch
        let before = allocs();
        for _ in 0..50 {
            sim.step(&mut s, &u, &mut rng).unwrap();
            sim.interaction_field(&s.herders, &s.targets, &mut f);
        }
        // Herders stay in the same bounding box size class; the grid never needs to grow.
        assert_eq!(allocs() - before, 0, "{n}x{m} {ie:?} {engine:?} allocated");

        let mut rngs: Vec<ChaCha8Rng> = (0..4).map(ChaCha8Rng::seed_from_u64).collect();
        let mut states: Vec<State> = rngs
            .iter_mut()
            .map(|r| State::sample(n, m, &ic, &ic, r).unwrap())
            .collect();
        let uu = vec![Vec2::new(-1.0, 0.5); 4 * n];
        sim.step_batch(&mut states, &uu, &mut rngs).unwrap();
        let before = allocs();
        for _ in 0..20 {
            sim.step_batch(&mut states, &uu, &mut rngs).unwrap();
        }
        assert_eq!(
            allocs() - before,
            0,
            "batch {n}x{m} {ie:?} {engine:?} allocated"
        );
    }
}
