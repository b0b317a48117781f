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
        let s = Simulator::from(&cfg);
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

/// The batched loop's allocations do not grow with the run: `run_batch` allocates its output
/// and sinks once per call, never per step (the same count for 0.2 s and for 1 s).
#[test]
fn a_batched_run_allocates_per_call_not_per_step() {
    use mrtune::sim::LaneParams;
    let count = |duration: f64, c: ControllerConfig| {
        let mut r = RigConfig::default();
        r.controller = c;
        r.simulation.duration_s = duration;
        r.simulation.window_s = [0.1, duration];
        let s = Simulator::from(&r);
        let sc = s.scenario(10.0);
        let lanes: Vec<LaneParams> = (0..mrtune::sim::batch_width() * 2 + 1)
            .map(|_| LaneParams {
                outer: s.outer,
                force_pi: s.force_pi,
            })
            .collect();
        let batch = allocations_of(|| {
            std::hint::black_box(s.run_batch(&sc, &lanes));
        });
        // the lone last lane runs in the scalar loop on a copy of the simulator
        let lone = allocations_of(|| {
            let one = s.with_lane(&lanes[0]);
            std::hint::black_box(one.workspace());
        });
        (batch, lone)
    };
    for c in [
        RigConfig::default().controller,
        ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        ControllerConfig::Skyhook(SkyhookConfig::default()),
    ] {
        let ((short, _), (long, lone)) = (count(0.2, c.clone()), count(1.0, c.clone()));
        assert_eq!(short, long, "{}: allocations grow with the steps", c.name());
        // the output and the sinks, plus the lone lane's simulator copy and workspace
        assert!(
            long <= 2 + lone,
            "{}: {long} allocations per call",
            c.name()
        );
    }
}
