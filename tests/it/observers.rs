//! What the engine tests share: observers that snapshot or record a run, and a thread pool.

use mrtune::ga::checkpoint;
use mrtune::ga::*;

/// Takes the engine's checkpoint bytes at generation `.0` (never when `None`).
pub struct SnapAt(pub Option<u64>, pub Option<Vec<u8>>);

impl SnapAt {
    pub fn at(generation: u64) -> Self {
        SnapAt(Some(generation), None)
    }
}

impl Observer for SnapAt {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        if Some(s.generation) == self.0 {
            self.1 = Some(checkpoint::to_bytes(e, "fp"));
        }
        Control::Continue
    }
}

/// Records every event of a run.
#[derive(Default)]
pub struct Events(pub Vec<Event>);

impl Observer for Events {
    fn on_event(&mut self, e: &Event) {
        self.0.push(e.clone());
    }
}

/// At most `evals` evaluations (and a generation cap that never binds first).
pub fn budget(evals: u64) -> Termination {
    Termination {
        max_evaluations: Some(evals),
        max_generations: Some(5_000),
        ..Default::default()
    }
}

/// Runs `f` on a pool of `threads` rayon threads.
pub fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}
