//! The simulation step loop allocates nothing: a counting global allocator watches one run on
//! this thread (other test threads are not counted).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use mrtune::config::{
    ControllerConfig, DamperModelConfig, FuzzyPidConfig, RigConfig, SkyhookConfig,
};
use mrtune::sim::Simulator;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations_of(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    f();
    ON.with(|o| o.set(false));
    COUNT.with(|c| c.get())
}

#[test]
fn a_run_on_a_prepared_workspace_allocates_nothing() {
    // the counter sees allocations made in its window
    assert_eq!(
        allocations_of(|| drop(std::hint::black_box(vec![1u8; 10]))),
        1
    );
    let mut cfgs = Vec::new();
    for c in [
        ControllerConfig::Passive,
        ControllerConfig::PassiveOn,
        RigConfig::default().controller,
        ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        ControllerConfig::Skyhook(SkyhookConfig::default()),
    ] {
        let mut r = RigConfig::default();
        r.controller = c;
        r.simulation.duration_s = 0.5;
        r.simulation.window_s = [0.1, 0.5];
        cfgs.push(r);
    }
    for m in [
        DamperModelConfig::HardPoint(Default::default()),
        DamperModelConfig::BoucWen(Default::default()),
    ] {
        let mut r = cfgs[2].clone();
        r.damper.model = m;
        cfgs.push(r);
    }
    for cfg in cfgs {
        let s = Simulator::new(&cfg);
        let sc = s.scenario(10.0);
        let mut ws = s.workspace();
        let n = allocations_of(|| {
            std::hint::black_box(s.run(&sc, &mut ws).unwrap());
        });
        assert_eq!(
            n,
            0,
            "{} / {:?}: {n} allocations",
            cfg.controller.name(),
            std::mem::discriminant(&cfg.damper.model)
        );
    }
}
