//! The simulator's control loop must not allocate (ARCHITECTURE.md §3.10): count heap
//! allocations over many steps of every plant with faults, noise and a baseline
//! controller active.

use plants::scenario::Scenario;
use plants::sim::{scenario_controller, Simulator};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only the test's own thread is counted: the harness's other threads may allocate
    /// at any time (one CI run saw 4 allocations that no rerun reproduced).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_does_not_allocate() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios");
    for name in [
        "helicopter-case3.toml",
        "helicopter-stuck-loe.toml",
        "wind-turbine-benchmark.toml",
        "dc-motor-ch5.toml",
        "aircraft-ch3.toml",
        "power-system.toml",
    ] {
        let s = Scenario::load(&dir.join(name)).unwrap();
        let mut ctrl = scenario_controller(&s).unwrap();
        let m = s.plant.spec().inputs.len();
        let steps = s.steps.min(500_000);
        let mut sim = Simulator::new(s);
        let mut u = vec![0.0; m];
        // First step may touch lazily initialised state; count from the second.
        let now = sim.now();
        let y = sim.measure().to_vec();
        ctrl.step(now, &y, &mut u);
        sim.advance(&u);
        let before = ALLOCS.load(Ordering::SeqCst);
        COUNTING.with(|c| c.set(true));
        for _ in 1..steps {
            let now = sim.now();
            sim.measure();
            ctrl.step(now, sim.measurement(), &mut u);
            sim.advance(&u);
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in {steps} steps",
            after - before
        );
    }
}
