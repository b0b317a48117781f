//! Canonical test problems with known optima (sphere, Rosenbrock, Rastrigin, Ackley, a bound
//! optimum, a constrained problem, and rotated ellipsoid and Rosenbrock that no
//! coordinate-wise operator can exploit), used by tests and benchmarks.

use super::core::{Evaluation, Problem};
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

/// Multi-objective test problems with known Pareto fronts (minimisation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MultiFunction {
    /// ZDT1 (Zitzler, Deb & Thiele 2000), x ∈ [0, 1]ⁿ: convex front f₂ = 1 − √f₁.
    Zdt1,
    /// ZDT2: non-convex front f₂ = 1 − f₁².
    Zdt2,
    /// Binh–Korn (BNH), x ∈ [0, 5] × [0, 3], f₁ = 4x² + 4y², f₂ = (x−5)² + (y−5)², subject to
    /// (x−5)² + y² ≤ 25 and (x−8)² + (y+3)² ≥ 7.7.
    Bnh,
}

/// A multi-objective test function as a problem; `cost` is the sum of the objectives.
#[derive(Debug, Clone)]
pub struct MultiProblem {
    pub function: MultiFunction,
    genes: GeneSet,
}

impl MultiProblem {
    /// ZDT problems in `dim` dimensions; BNH has two whatever `dim`.
    pub fn new(function: MultiFunction, dim: usize) -> Self {
        let bounds: Vec<(f64, f64)> = match function {
            MultiFunction::Zdt1 | MultiFunction::Zdt2 => vec![(0.0, 1.0); dim],
            MultiFunction::Bnh => vec![(0.0, 5.0), (0.0, 3.0)],
        };
        let genes = GeneSet {
            genes: bounds
                .iter()
                .enumerate()
                .map(|(i, &(lo, hi))| Gene::real(&format!("x{i}"), "-", lo, hi, Scale::Linear))
                .collect(),
            ordered: Vec::new(),
        };
        MultiProblem { function, genes }
    }

    /// The objectives and the violation at `x`.
    pub fn value(&self, x: &[f64]) -> (Vec<f64>, f64) {
        match self.function {
            MultiFunction::Zdt1 | MultiFunction::Zdt2 => {
                let n = x.len();
                let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (n - 1).max(1) as f64;
                let r = x[0] / g;
                let h = if self.function == MultiFunction::Zdt1 {
                    1.0 - libm::sqrt(r)
                } else {
                    1.0 - r * r
                };
                (vec![x[0], g * h], 0.0)
            }
            MultiFunction::Bnh => {
                let (a, b) = (x[0], x[1]);
                let f1 = 4.0 * a * a + 4.0 * b * b;
                let f2 = (a - 5.0).powi(2) + (b - 5.0).powi(2);
                let g1 = ((a - 5.0).powi(2) + b * b - 25.0).max(0.0);
                let g2 = (7.7 - (a - 8.0).powi(2) - (b + 3.0).powi(2)).max(0.0);
                (vec![f1, f2], g1 + g2)
            }
        }
    }

    /// The hypervolume reference point used by the tests.
    pub fn reference(&self) -> Vec<f64> {
        match self.function {
            MultiFunction::Zdt1 | MultiFunction::Zdt2 => vec![1.1, 1.1],
            MultiFunction::Bnh => vec![140.0, 55.0],
        }
    }

    /// The hypervolume of the true front against [`MultiProblem::reference`]: closed forms for
    /// ZDT1 (0.1 + 2/3 + 0.11) and ZDT2 (0.1 + 1/3 + 0.11); for BNH the front of a dense
    /// sampling of its analytic Pareto set (x = y ∈ [0, 3], then y = 3, x ∈ [3, 5]).
    pub fn optimal_hypervolume(&self) -> f64 {
        match self.function {
            MultiFunction::Zdt1 => 0.1 + 2.0 / 3.0 + 0.11,
            MultiFunction::Zdt2 => 0.1 + 1.0 / 3.0 + 0.11,
            MultiFunction::Bnh => {
                let mut pts = Vec::new();
                for k in 0..=30_000 {
                    let t = 3.0 * k as f64 / 30_000.0;
                    pts.push(self.value(&[t, t]).0);
                }
                for k in 0..=20_000 {
                    let t = 3.0 + 2.0 * k as f64 / 20_000.0;
                    pts.push(self.value(&[t, 3.0]).0);
                }
                super::nsga2::hypervolume(&pts, &self.reference())
            }
        }
    }
}

impl Problem for MultiProblem {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        let (objectives, violation) = self.value(x);
        Evaluation {
            cost: objectives.iter().sum(),
            objectives,
            violation,
            failure: None,
            report: Default::default(),
        }
    }
    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(self.reference())
    }
}
