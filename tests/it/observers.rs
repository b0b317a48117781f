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

/// Saves as `tune` does, every `every` generations: the cache log in `log` (appended at its
/// length as the saver knows it, whatever lies past it dropped) and each checkpoint by
/// generation.
pub struct LogSaver {
    pub every: u64,
    pub cache: checkpoint::CacheLog,
    pub log: Vec<u8>,
    pub checkpoints: Vec<(u64, Vec<u8>)>,
}

impl LogSaver {
    pub fn new(every: u64) -> Self {
        LogSaver {
            every,
            cache: checkpoint::CacheLog::default(),
            log: Vec::new(),
            checkpoints: Vec::new(),
        }
    }

    /// Goes on from a resumed checkpoint's log.
    pub fn resumed(every: u64, cache: checkpoint::CacheLog, log: Vec<u8>) -> Self {
        LogSaver {
            every,
            cache,
            log,
            checkpoints: Vec::new(),
        }
    }
}

impl Observer for LogSaver {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        if (s.generation + 1).is_multiple_of(self.every) {
            let saved = checkpoint::save(e, "fp", &mut self.cache);
            self.log.truncate(saved.at as usize);
            self.log.extend_from_slice(&saved.append);
            self.checkpoints.push((s.generation, saved.checkpoint));
        }
        Control::Continue
    }
}
