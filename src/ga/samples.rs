//! Canonical test problems with known optima (sphere, Rosenbrock, Rastrigin, Ackley, a bound
//! optimum, a constrained problem, and rotated ellipsoid and Rosenbrock that no
//! coordinate-wise operator can exploit), used by tests and benchmarks.

use super::engine::{Evaluation, Problem};
use super::genes::{Gene, GeneSet, Scale};

/// Which function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    /// Σ x², optimum 0 at 0, bounds [−5.12, 5.12].
    Sphere,
    /// Σ 100(x_{i+1} − x_i²)² + (1 − x_i)², optimum 0 at 1, bounds [−5, 10].
    Rosenbrock,
    /// 10n + Σ x² − 10 cos 2πx, optimum 0 at 0, bounds [−5.12, 5.12].
    Rastrigin,
    /// Ackley, optimum 0 at 0, bounds [−32.768, 32.768].
    Ackley,
    /// Σ (x − 6)² on [−5, 5]: optimum 25n at the upper bound 5.
    BoundOptimum,
    /// min Σ x² s.t. Σ x ≥ n (g = n − Σ x ≤ 0), optimum n at x = 1, bounds [−5, 5].
    Constrained,
    /// Σ 10^(6 i/(n−1)) z_i², z = R x with a fixed rotation R: condition 1e6, not
    /// separable; optimum 0 at 0, bounds [−5, 5].
    RotatedEllipsoid,
    /// Rosenbrock of z = R (x − 1) + 1: optimum 0 at x = 1, bounds [−5, 5].
    RotatedRosenbrock,
}

/// A fixed random rotation (Gram–Schmidt of a seeded Gaussian matrix), row-major.
fn rotation(n: usize) -> Vec<f64> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x005E_ED0F_0123);
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(n);
    while q.len() < n {
        let mut v: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
        for u in &q {
            let d: f64 = v.iter().zip(u).map(|(a, b)| a * b).sum();
            for (x, y) in v.iter_mut().zip(u) {
                *x -= d * y;
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-8 {
            q.push(v.iter().map(|x| x / norm).collect());
        }
    }
    q.concat()
}

/// A test function as a problem in `dim` dimensions.
#[derive(Debug, Clone)]
pub struct TestProblem {
    pub function: Function,
    genes: GeneSet,
    rot: Vec<f64>,
}

impl TestProblem {
    pub fn new(function: Function, dim: usize) -> Self {
        let (lo, hi) = match function {
            Function::Sphere | Function::Rastrigin => (-5.12, 5.12),
            Function::Rosenbrock => (-5.0, 10.0),
            Function::Ackley => (-32.768, 32.768),
            Function::BoundOptimum
            | Function::Constrained
            | Function::RotatedEllipsoid
            | Function::RotatedRosenbrock => (-5.0, 5.0),
        };
        let genes = GeneSet {
            genes: (0..dim)
                .map(|i| Gene::real(&format!("x{i}"), "-", lo, hi, Scale::Linear))
                .collect(),
            ordered: Vec::new(),
        };
        let rot = match function {
            Function::RotatedEllipsoid | Function::RotatedRosenbrock => rotation(dim),
            _ => Vec::new(),
        };
        TestProblem {
            function,
            genes,
            rot,
        }
    }

    /// The optimal cost.
    pub fn optimum(&self) -> f64 {
        let n = self.genes.len() as f64;
        match self.function {
            Function::BoundOptimum => n,
            Function::Constrained => n,
            _ => 0.0,
        }
    }

    /// The cost at `x` (and its violation).
    pub fn value(&self, x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        match self.function {
            Function::Sphere => (x.iter().map(|v| v * v).sum(), 0.0),
            Function::Rosenbrock => (
                x.windows(2)
                    .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                    .sum(),
                0.0,
            ),
            Function::Rastrigin => (
                10.0 * n
                    + x.iter()
                        .map(|v| v * v - 10.0 * libm::cos(2.0 * std::f64::consts::PI * v))
                        .sum::<f64>(),
                0.0,
            ),
            Function::Ackley => {
                let s1 = x.iter().map(|v| v * v).sum::<f64>() / n;
                let s2 = x
                    .iter()
                    .map(|v| libm::cos(2.0 * std::f64::consts::PI * v))
                    .sum::<f64>()
                    / n;
                (
                    -20.0 * libm::exp(-0.2 * s1.sqrt()) - libm::exp(s2)
                        + 20.0
                        + std::f64::consts::E,
                    0.0,
                )
            }
            // (x − 6)² has its minimum over [−5, 5] at x = 5 with value 1 per dimension
            Function::BoundOptimum => (x.iter().map(|v| (v - 6.0).powi(2)).sum(), 0.0),
            Function::Constrained => {
                let g = n - x.iter().sum::<f64>();
                (x.iter().map(|v| v * v).sum(), g.max(0.0))
            }
            Function::RotatedEllipsoid => {
                let d = x.len();
                let mut f = 0.0;
                for i in 0..d {
                    let z: f64 = (0..d).map(|j| self.rot[i * d + j] * x[j]).sum();
                    let e = if d > 1 {
                        6.0 * i as f64 / (d - 1) as f64
                    } else {
                        0.0
                    };
                    f += libm::pow(10.0, e) * z * z;
                }
                (f, 0.0)
            }
            Function::RotatedRosenbrock => {
                let d = x.len();
                let z: Vec<f64> = (0..d)
                    .map(|i| {
                        (0..d)
                            .map(|j| self.rot[i * d + j] * (x[j] - 1.0))
                            .sum::<f64>()
                            + 1.0
                    })
                    .collect();
                (
                    z.windows(2)
                        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                        .sum(),
                    0.0,
                )
            }
        }
    }
}

impl Problem for TestProblem {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        let (cost, violation) = self.value(x);
        Evaluation {
            violation,
            ..Evaluation::feasible(cost)
        }
    }
}
