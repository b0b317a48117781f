//! `0..n` for the step loops, with a `next` that is inlined at every optimisation level.
//!
//! At opt-level 1 (the MPI tests' build in `.ci/run`) `Range::next` stayed an out-of-line call
//! inside the instruction-set copies of the step loops and the kernels inlined into them:
//! `tune configs/quick.toml --threads 1` spent over 40 % of its time in `Range` methods and
//! took 20.2 s, against 3.4 s with this iterator (docs/benchmarks.md). At opt-level 3 the loops
//! unroll either way. Same indices in the same order, so no result can change. The step
//! loops of `sim/` and the kernels of `model/` use it; `control/` keeps plain ranges (it
//! imports nothing of `model/`).

/// The indices `0..n`.
#[inline(always)]
pub(crate) const fn upto(n: usize) -> Upto {
    Upto { next: 0, end: n }
}

/// The iterator of [`upto`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Upto {
    next: usize,
    end: usize,
}

impl Iterator for Upto {
    type Item = usize;
    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        if self.next < self.end {
            self.next += 1;
            Some(self.next - 1)
        } else {
            None
        }
    }
}
