//! (b) The SDP: LMIs (24) and the pole-region disks assembled into clarabel's conic form,
//! solved, and the solution turned into certified [`Gains`] (feature `design`).

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, Matrix2, Vector2};

use super::certificate::{
    CertifyError, Check, DesignOptions, EPS1, certify_parts, lmi_matrices, min_eigenvalue_2,
    pole_region_matrices, validate_model,
};
use crate::ModelError;
use crate::fuzzy::TsModel;
use crate::gains::{Certificate, Gains};
use crate::tyre::Tyre;

/// Why a design produced no gains.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// An option out of range, an unusable model, or a certificate of the solver's result
    /// that does not hold: what checking a gains file can find too.
    #[error(transparent)]
    Certify(#[from] CertifyError),
    /// The solver proved the LMIs infeasible (possibly at reduced accuracy).
    #[error("the LMIs are infeasible (solver status {status:?})")]
    Infeasible {
        /// clarabel's status: `PrimalInfeasible` or `AlmostPrimalInfeasible`.
        status: SolverStatus,
    },
    /// The solver stopped near a solution but not within tolerance; no gains are returned.
    #[error("the solve was inaccurate (status {status:?}, objective rho {rho})")]
    Inaccurate {
        /// clarabel's status (`AlmostSolved`).
        status: SolverStatus,
        /// The objective it reached.
        rho: f64,
    },
    /// The solver failed (iteration/time limit, numerical error, lack of progress, unbounded).
    #[error("the solver failed with status {status:?}")]
    SolverFailed {
        /// clarabel's status.
        status: SolverStatus,
    },
    /// clarabel rejected the problem data.
    #[error("solver setup: {0}")]
    Setup(String),
}

impl From<ModelError> for DesignError {
    fn from(e: ModelError) -> Self {
        Self::Certify(CertifyError::Model(e))
    }
}

/// A design with the solver-side details that the gains file does not need.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The gains, with their recomputed certificate.
    pub gains: Gains,
    /// `Y_i = X L_i` as the solver returned them.
    pub y: [Vector2<f64>; 4],
    /// Interior-point iterations.
    pub iterations: u32,
    /// Wall time of set-up and solve, seconds.
    pub solve_time_s: f64,
}

/// Designs the observer: solves (25) subject to (24) and the pole-region LMIs.
///
/// Never returns gains from a solve whose status is not [`SolverStatus::Solved`], and never
/// returns gains whose recomputed certificate fails. The `tyre` is recorded in the gains
/// file; the premise bounds are taken from `model` as given.
pub fn design(model: &TsModel, tyre: &Tyre, options: &DesignOptions) -> Result<Gains, DesignError> {
    design_detailed(model, tyre, options).map(|d| d.gains)
}

/// [`design`] with the solver's Y_i, iteration count and time.
pub fn design_detailed(
    model: &TsModel,
    tyre: &Tyre,
    options: &DesignOptions,
) -> Result<Design, DesignError> {
    options.validate()?;
    validate_model(model)?;
    tyre.validate()?;
    // The same BLAS arithmetic whatever OPENBLAS_NUM_THREADS says, so the same inputs give
    // the same gains to the last bit on a given machine (see openblas-link).
    openblas_link::pin_single_thread();
    let started = Instant::now();

    let problem = Problem::build(model, options);
    let settings = DefaultSettingsBuilder::<f64>::default()
        .verbose(options.verbose)
        .max_iter(options.max_iter)
        // The cones are small and dense; splitting them into cliques only adds variables
        // (and it hid the infeasibility certificate of the zero-slip envelope).
        .chordal_decomposition_enable(false)
        .build()
        .map_err(|e| DesignError::Setup(e.to_string()))?;
    let p = CscMatrix::<f64>::zeros((VARS, VARS));
    let mut solver = DefaultSolver::new(
        &p,
        &problem.objective,
        &problem.a,
        &problem.b,
        &problem.cones,
        settings,
    )
    .map_err(|e| DesignError::Setup(e.to_string()))?;
    solver.solve();
    let status = solver.solution.status;
    match status {
        SolverStatus::Solved => {}
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            return Err(DesignError::Infeasible { status });
        }
        SolverStatus::AlmostSolved => {
            return Err(DesignError::Inaccurate {
                status,
                rho: solver.solution.obj_val,
            });
        }
        _ => return Err(DesignError::SolverFailed { status }),
    }
    let mut vars = Vars::from_slice(&solver.solution.x);
    vars.eps1 *= problem.eps1_unit;
    let iterations = solver.solution.iterations;

    let x_inv = vars
        .x
        .try_inverse()
        .ok_or(CertifyError::CertificateFailed {
            which: Check::LyapunovPositive,
            eigenvalue: min_eigenvalue_2(&vars.x),
        })?;
    let l = vars.y.map(|y| x_inv * y);
    let gamma = vars.rho.max(0.0).sqrt();
    let mut gains = Gains {
        gamma,
        x: [
            [vars.x[(0, 0)], vars.x[(0, 1)]],
            [vars.x[(1, 0)], vars.x[(1, 1)]],
        ],
        l: l.map(|l| [l[0], l[1]]),
        envelope: model.envelope,
        bounds: model.bounds,
        vehicle: model.vehicle,
        tyre: *tyre,
        settings: options.settings(),
        certificate: Certificate {
            x_min_eigenvalue: f64::NAN,
            lmi_max_eigenvalues: [f64::NAN; 4],
            pole_region_max_eigenvalues: Vec::new(),
            eps1: vars.eps1,
            eps2: vars.eps2,
        },
    };
    gains.certificate = certify_parts(model, &gains, options)?;
    Ok(Design {
        gains,
        y: vars.y,
        iterations,
        solve_time_s: started.elapsed().as_secs_f64(),
    })
}

/// Number of decision variables: X (3), Y_1..Y_4 (8), ε1, ε2, ρ.
const VARS: usize = 14;
const IDX_EPS1: usize = 11;
const IDX_EPS2: usize = 12;
const IDX_RHO: usize = 13;

/// Decision variables, unpacked.
#[derive(Debug, Clone, Copy)]
struct Vars {
    x: Matrix2<f64>,
    y: [Vector2<f64>; 4],
    eps1: f64,
    eps2: f64,
    rho: f64,
}

impl Vars {
    /// Layout: x11, x12, x22, y_1 (2), .., y_4 (2), ε1, ε2, ρ.
    fn from_slice(z: &[f64]) -> Self {
        let at = |k: usize| z.get(k).copied().unwrap_or(f64::NAN);
        Self {
            x: Matrix2::new(at(0), at(1), at(1), at(2)),
            y: std::array::from_fn(|i| Vector2::new(at(3 + 2 * i), at(4 + 2 * i))),
            eps1: at(IDX_EPS1),
            eps2: at(IDX_EPS2),
            rho: at(IDX_RHO),
        }
    }

    fn unit(k: Option<usize>) -> Self {
        let mut z = [0.0; VARS];
        if let Some(k) = k {
            z[k] = 1.0;
        }
        Self::from_slice(&z)
    }
}

/// The conic program `min qᵀz  s.t.  b − A z ∈ K` in clarabel's form.
struct Problem {
    objective: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    /// ε1 = eps1_unit · z[IDX_EPS1].
    eps1_unit: f64,
}

/// One affine matrix constraint `G(z) = G0 + Σ z_k G_k ⪰ 0`.
struct Affine {
    g0: DMatrix<f64>,
    gk: Vec<DMatrix<f64>>,
}

impl Problem {
    fn build(model: &TsModel, options: &DesignOptions) -> Self {
        let delta = options.margin;
        // A large u makes the ε1 pair badly scaled (ε1 u in Θ against −ε1 I, with the best
        // ε1 ≈ ‖X‖/√u). For u > 1 the solver therefore works with ε̂1 = u ε1 and the ε1 block
        // rows and columns multiplied by t = √u, a congruence that leaves definiteness alone:
        // all three entries become O(√u ‖X‖).
        let (eps1_unit, t) = if options.u > 1.0 {
            (1.0 / options.u, options.u.sqrt())
        } else {
            (1.0, 1.0)
        };
        // Every constraint is evaluated through the same functions as the certificate: the
        // affine maps are read off at z = 0 and at the unit vectors.
        let eval = |vars: &Vars| -> Vec<DMatrix<f64>> {
            let mut out = Vec::with_capacity(9);
            // X − δI ⪰ 0
            out.push(DMatrix::from_fn(2, 2, |r, c| vars.x[(r, c)]));
            // −F − δI ⪰ 0 for (24) and for the disks.
            let eps1 = vars.eps1 * eps1_unit;
            for mut m in lmi_matrices(model, &vars.x, &vars.y, eps1, vars.eps2, vars.rho, options) {
                for k in EPS1..EPS1 + 2 {
                    m.row_mut(k).scale_mut(t);
                    m.column_mut(k).scale_mut(t);
                }
                out.push(-m);
            }
            for m in pole_region_matrices(model, &vars.x, &vars.y, options) {
                out.push(-m);
            }
            out
        };
        let at_zero = eval(&Vars::unit(None));
        let mut affine: Vec<Affine> = at_zero
            .into_iter()
            .map(|g0| {
                let n = g0.nrows();
                Affine {
                    g0: g0 - DMatrix::identity(n, n) * delta,
                    gk: Vec::with_capacity(VARS),
                }
            })
            .collect();
        for k in 0..VARS {
            for (c, m) in affine.iter_mut().zip(eval(&Vars::unit(Some(k)))) {
                // The maps are affine, so G_k = G(e_k) − G(0) (the δI shift cancels).
                let n = m.nrows();
                let gk = m - (&c.g0 + DMatrix::identity(n, n) * delta);
                c.gk.push(gk);
            }
        }

        let mut rows_i = Vec::new();
        let mut cols_j = Vec::new();
        let mut vals = Vec::new();
        let mut b = Vec::new();
        let mut cones = Vec::new();
        for c in &affine {
            let row0 = b.len();
            b.extend(svec(&c.g0));
            for (k, gk) in c.gk.iter().enumerate() {
                for (offset, v) in svec(gk).into_iter().enumerate() {
                    if v != 0.0 {
                        rows_i.push(row0 + offset);
                        cols_j.push(k);
                        // s = b − A z = svec(G0) + Σ z_k svec(G_k)  ⇒  A_k = −svec(G_k).
                        vals.push(-v);
                    }
                }
            }
            cones.push(SupportedConeT::PSDTriangleConeT(c.g0.nrows()));
        }
        // ε1 ≤ eps1_max: with u = 0 the optimum is otherwise at infinity. For u > 1 the ε1 u
        // term in Θ bounds ε1 near ‖X‖/√u by itself, and the cap (eps1_max·u in scaled units)
        // would only spoil the scaling, so it is left out.
        if options.u <= 1.0 {
            rows_i.push(b.len());
            cols_j.push(IDX_EPS1);
            vals.push(1.0);
            b.push(options.eps1_max);
            cones.push(SupportedConeT::NonnegativeConeT(1));
        }
        // ε1, ε2 ≥ δ are implied by the −ε diagonal entries of (24).

        let mut objective = vec![0.0; VARS];
        objective[IDX_RHO] = 1.0;
        let a = CscMatrix::new_from_triplets(b.len(), VARS, rows_i, cols_j, vals);
        Self {
            objective,
            a,
            b,
            cones,
            eps1_unit,
        }
    }
}

/// clarabel's vectorisation of a symmetric matrix for `PSDTriangleConeT`: the upper triangle
/// column by column, `(0,0), (0,1), (1,1), (0,2), …`, with each off-diagonal entry scaled by √2
/// so that `⟨svec(A), svec(B)⟩ = tr(AB)` (see `mat_to_svec` in clarabel's
/// `algebra/dense/matrix_math.rs`).
fn svec(m: &DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut out = Vec::with_capacity(n * (n + 1) / 2);
    for col in 0..n {
        for row in 0..=col {
            if row == col {
                out.push(m[(row, col)]);
            } else {
                out.push((m[(row, col)] + m[(col, row)]) * std::f64::consts::FRAC_1_SQRT_2);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::certificate::max_eigenvalue;
    use crate::design::{certify, honest_u};
    use crate::fuzzy::Envelope;
    use crate::tyre::Surface;
    use crate::vehicle::{GRAVITY_MPS2, QuarterVehicle};
    use nalgebra::{Complex, SMatrix, SymmetricEigen};

    fn setup(surface: Surface) -> (Tyre, TsModel) {
        let tyre = Tyre::from(surface);
        let m = TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()).unwrap();
        (tyre, m)
    }

    fn solve(
        a: &CscMatrix<f64>,
        b: &[f64],
        q: &[f64],
        cones: &[SupportedConeT<f64>],
    ) -> (SolverStatus, Vec<f64>) {
        let settings = DefaultSettingsBuilder::<f64>::default()
            .verbose(false)
            .build()
            .unwrap();
        let p = CscMatrix::<f64>::zeros((q.len(), q.len()));
        let mut solver = DefaultSolver::new(&p, q, a, b, cones, settings).unwrap();
        solver.solve();
        (solver.solution.status, solver.solution.x.clone())
    }

    /// Dense A (rows = svec entries) to CSC.
    fn csc(rows: &[Vec<f64>], ncols: usize) -> CscMatrix<f64> {
        let (mut i, mut j, mut v) = (vec![], vec![], vec![]);
        for (r, row) in rows.iter().enumerate() {
            for (c, x) in row.iter().enumerate() {
                if *x != 0.0 {
                    i.push(r);
                    j.push(c);
                    v.push(*x);
                }
            }
        }
        CscMatrix::new_from_triplets(rows.len(), ncols, i, j, v)
    }

    /// Proves the triangle convention: two tiny SDPs whose answers depend on the √2 scaling
    /// of the off-diagonal entries and on their order.
    #[test]
    fn svec_convention_solves_tiny_sdps_with_known_answers() {
        // (1) min t  s.t.  t I − M ⪰ 0  ⇒  t = λ_max(M). M has distinct off-diagonals so a
        //     wrong order or scale changes the answer.
        let m = DMatrix::from_row_slice(3, 3, &[2.0, 1.0, -0.5, 1.0, 0.5, 0.3, -0.5, 0.3, -1.0]);
        let lambda_max = max_eigenvalue(&m);
        // s = b − A t = svec(−M) + t svec(I)  ⇒  b = svec(−M), A = −svec(I).
        let b = svec(&(-&m));
        let a_rows: Vec<Vec<f64>> = svec(&DMatrix::identity(3, 3))
            .into_iter()
            .map(|v| vec![-v])
            .collect();
        let (status, t) = solve(
            &csc(&a_rows, 1),
            &b,
            &[1.0],
            &[SupportedConeT::PSDTriangleConeT(3)],
        );
        assert_eq!(status, SolverStatus::Solved);
        assert!((t[0] - lambda_max).abs() < 1e-6, "{} vs {lambda_max}", t[0]);

        // (2) min x11 + x22  s.t.  [[x11, 1], [1, x22]] ⪰ 0  ⇒  x11 x22 ≥ 1, optimum 2 at (1, 1).
        //     Without the √2 the constraint would read x11 x22 ≥ 2 or ≥ 1/2.
        let g0 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        let g1 = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let g2 = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let (s1, s2) = (svec(&g1), svec(&g2));
        let a_rows: Vec<Vec<f64>> = (0..3).map(|k| vec![-s1[k], -s2[k]]).collect();
        let (status, x) = solve(
            &csc(&a_rows, 2),
            &svec(&g0),
            &[1.0, 1.0],
            &[SupportedConeT::PSDTriangleConeT(2)],
        );
        assert_eq!(status, SolverStatus::Solved);
        assert!(
            (x[0] - 1.0).abs() < 1e-6 && (x[1] - 1.0).abs() < 1e-6,
            "{x:?}"
        );
    }

    #[test]
    fn svec_is_the_upper_triangle_by_columns_with_sqrt2() {
        let m = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 4.0, 2.0, 3.0, 5.0, 4.0, 5.0, 6.0]);
        let r2 = std::f64::consts::SQRT_2;
        let expected = [1.0, 2.0 * r2, 3.0, 4.0 * r2, 5.0 * r2, 6.0];
        for (a, b) in svec(&m).iter().zip(expected) {
            assert!((a - b).abs() < 1e-12);
        }
        // ⟨svec A, svec B⟩ = tr(AB)
        let n = DMatrix::from_row_slice(3, 3, &[0.5, -1.0, 0.2, -1.0, 2.0, 0.7, 0.2, 0.7, -3.0]);
        let dot: f64 = svec(&m).iter().zip(svec(&n)).map(|(a, b)| a * b).sum();
        assert!((dot - (&m * &n).trace()).abs() < 1e-12);
    }

    /// Ψ_i of eq. (23), the 7×7 matrix before the Schur complement, built independently of
    /// [`lmi_matrices`] from L_i (not Y_i).
    #[allow(clippy::too_many_arguments)]
    fn psi_23(
        model: &TsModel,
        rule: usize,
        x: &Matrix2<f64>,
        l: &Vector2<f64>,
        eps1: f64,
        eps2: f64,
        rho: f64,
        u: f64,
        h_scale: f64,
        e: f64,
    ) -> SMatrix<f64, 7, 7> {
        let a_bar = model.a[rule] - l * model.c;
        let h = model.b1 * h_scale;
        let phi = a_bar.transpose() * x
            + x * a_bar
            + x * x / eps1
            + Matrix2::identity() * (eps1 * u)
            + x * h * h.transpose() * x / eps2
            + Matrix2::identity();
        let mut psi = SMatrix::<f64, 7, 7>::zeros();
        psi.fixed_view_mut::<2, 2>(0, 0).copy_from(&phi);
        psi.fixed_view_mut::<2, 1>(0, 2).copy_from(&(x * model.b1));
        psi.fixed_view_mut::<2, 1>(0, 3).copy_from(&(-(x * l)));
        psi.fixed_view_mut::<2, 2>(0, 4).copy_from(x);
        psi.fixed_view_mut::<2, 1>(0, 6).copy_from(&(x * model.b2));
        let upper = psi;
        psi += upper.transpose();
        psi.fixed_view_mut::<2, 2>(0, 0).copy_from(&phi);
        psi[(2, 2)] = -rho + eps2 * e * e;
        for k in 3..7 {
            psi[(k, k)] = -rho;
        }
        psi
    }

    fn max_eig_7(m: &SMatrix<f64, 7, 7>) -> f64 {
        SymmetricEigen::new(*m).eigenvalues.max()
    }

    fn eigenvalues_2(m: &Matrix2<f64>) -> [Complex<f64>; 2] {
        let ev = m.complex_eigenvalues();
        [ev[0], ev[1]]
    }

    fn gains_parts(g: &Gains) -> (Matrix2<f64>, [Vector2<f64>; 4]) {
        let x = Matrix2::new(g.x[0][0], g.x[0][1], g.x[1][0], g.x[1][1]);
        (x, g.l.map(|l| Vector2::new(l[0], l[1])))
    }

    #[test]
    fn dry_asphalt_design_is_feasible_and_its_certificate_holds_independently() {
        let (tyre, model) = setup(Surface::DryAsphalt);
        let options = DesignOptions::default();
        let d = design_detailed(&model, &tyre, &options).expect("dry asphalt must be feasible");
        let g = &d.gains;
        assert!(g.gamma.is_finite() && g.gamma > 0.0);
        g.validate("test").unwrap();
        let (x, l) = gains_parts(g);
        let rho = g.gamma * g.gamma;
        let (eps1, eps2) = (g.certificate.eps1, g.certificate.eps2);
        assert!(eps1 > 0.0 && eps2 > 0.0 && eps1 <= options.eps1_max * (1.0 + 1e-9));

        // Y_i = X L_i, i.e. L_i = X⁻¹ Y_i (not the paper's Y_i X⁻¹).
        for (y, l) in d.y.iter().zip(&l) {
            assert!((x * l - y).norm() < 1e-9 * (1.0 + y.norm()));
        }

        // X > 0.
        let x_eigs = SymmetricEigen::new(x).eigenvalues;
        assert!(x_eigs.min() > 0.0);
        assert_eq!(x[(0, 1)], x[(1, 0)]);

        for (rule, l_rule) in l.iter().enumerate() {
            // Eq. (23) before the Schur complement: Ψ_i < 0 (with ε > 0 this is (24) < 0).
            let psi = psi_23(&model, rule, &x, l_rule, eps1, eps2, rho, 0.0, 0.1, 1.0);
            let psi_max = max_eig_7(&psi);
            assert!(psi_max < 0.0, "rule {rule}: Ψ max eigenvalue {psi_max}");

            // The error poles lie in the disk and in the open left half-plane.
            let a_bar = model.a[rule] - l_rule * model.c;
            for lambda in eigenvalues_2(&a_bar) {
                let dist = (lambda - Complex::new(options.pole_center, 0.0)).norm();
                assert!(
                    dist < options.pole_radius,
                    "rule {rule}: pole {lambda} outside disk"
                );
                assert!(lambda.re < 0.0);
            }
            // Common Lyapunov function: Ā_iᵀX + XĀ_i < 0 for every rule ...
            let lyap = a_bar.transpose() * x + x * a_bar;
            assert!(SymmetricEigen::new(lyap).eigenvalues.max() < 0.0);
        }
        // ... so every blend Σ μ_i Ā_i is stable too (spot-check a few).
        for grades in [
            [0.25; 4],
            [0.7, 0.1, 0.1, 0.1],
            [0.0, 0.5, 0.5, 0.0],
            [0.1, 0.0, 0.0, 0.9],
        ] {
            let blend = (0..4).fold(Matrix2::zeros(), |acc, i| {
                acc + (model.a[i] - l[i] * model.c) * grades[i]
            });
            for lambda in eigenvalues_2(&blend) {
                assert!(lambda.re < 0.0);
            }
        }

        // The stored certificate is what a recomputation from the file's numbers gives.
        let again = certify(g).unwrap();
        assert_eq!(&again, &g.certificate);
        for m in lmi_matrices(&model, &x, &l.map(|l| x * l), eps1, eps2, rho, &options) {
            assert!(max_eigenvalue(&m) < 0.0);
        }
    }

    /// lmi_matrices (24) and Ψ (23) agree on definiteness on both sides of the optimum.
    #[test]
    fn schur_complement_matches_eq_23() {
        let (tyre, model) = setup(Surface::WetAsphalt);
        let options = DesignOptions {
            u: 1e-3,
            ..DesignOptions::default()
        };
        let g = design(&model, &tyre, &options).unwrap();
        let (x, l) = gains_parts(&g);
        let y = l.map(|l| x * l);
        let (eps1, eps2) = (g.certificate.eps1, g.certificate.eps2);
        let mut saw = [false; 2];
        for scale in [1e-3, 0.01, 0.1, 0.5, 0.9, 1.0, 1.1, 2.0, 10.0] {
            let rho = g.gamma * g.gamma * scale;
            let big = lmi_matrices(&model, &x, &y, eps1, eps2, rho, &options);
            for (rule, m24) in big.iter().enumerate() {
                let psi = psi_23(
                    &model, rule, &x, &l[rule], eps1, eps2, rho, options.u, 0.1, 1.0,
                );
                let neg_24 = max_eigenvalue(m24) < 0.0;
                let neg_23 = max_eig_7(&psi) < 0.0;
                assert_eq!(neg_24, neg_23, "rule {rule}, rho scale {scale}");
                saw[usize::from(neg_24)] = true;
            }
        }
        assert!(
            saw[0] && saw[1],
            "the sweep must cross the feasibility boundary"
        );
    }

    #[test]
    fn zero_slip_envelope_is_infeasible() {
        let tyre = Tyre::from(Surface::DryAsphalt);
        let env = Envelope {
            slip_min: 0.0,
            ..Envelope::default()
        };
        let model = TsModel::new(&tyre, QuarterVehicle::default(), env).unwrap();
        assert_eq!(model.bounds.fv_min, 0.0);
        match design(&model, &tyre, &DesignOptions::default()) {
            Err(DesignError::Infeasible { .. }) => {}
            other => panic!("expected Infeasible, got {other:?}"),
        }
    }

    #[test]
    fn honest_u_makes_the_design_infeasible() {
        for surface in [Surface::DryAsphalt, Surface::WetCobblestone] {
            let (tyre, model) = setup(surface);
            let u = honest_u(&model, &tyre);
            assert!(u.is_finite());
            // The analytic reason: the Lipschitz constant exceeds g·f_v,min by far.
            let limit = GRAVITY_MPS2 * model.bounds.fv_min;
            assert!(
                u.sqrt() > 10.0 * limit,
                "{surface:?}: √u {} vs {limit}",
                u.sqrt()
            );
            let options = DesignOptions {
                u,
                ..DesignOptions::default()
            };
            match design(&model, &tyre, &options) {
                Err(DesignError::Infeasible { .. }) => {}
                other => panic!("{surface:?}: expected Infeasible, got {other:?}"),
            }
        }
    }

    /// The feasibility limit √u < g f_v,min is sharp: just below it the LMI is feasible,
    /// just above it it is not (nothing else in (24) couples to a pure v error that strongly).
    #[test]
    fn u_feasibility_limit_is_g_fv_min() {
        let (tyre, model) = setup(Surface::DryAsphalt);
        let limit = GRAVITY_MPS2 * model.bounds.fv_min;
        let with_u = |u: f64| DesignOptions {
            u,
            ..DesignOptions::default()
        };
        assert!(matches!(
            design(&model, &tyre, &with_u((1.2 * limit).powi(2))),
            Err(DesignError::Infeasible { .. })
        ));
        assert!(design(&model, &tyre, &with_u((0.5 * limit).powi(2))).is_ok());
    }

    #[test]
    fn gains_round_trip_through_toml() {
        let (tyre, model) = setup(Surface::WetCobblestone);
        let g = design(&model, &tyre, &DesignOptions::default()).unwrap();
        let text = g.to_toml_string().unwrap();
        let back = Gains::from_toml_str(&text, "round-trip").unwrap();
        assert_eq!(back, g);
        assert_eq!(certify(&back).unwrap(), g.certificate);
    }

    #[test]
    fn tampered_gains_fail_the_certificate() {
        let (tyre, model) = setup(Surface::DryAsphalt);
        let g = design(&model, &tyre, &DesignOptions::default()).unwrap();

        let mut smaller_gamma = g.clone();
        smaller_gamma.gamma *= 0.5;
        assert!(matches!(
            certify(&smaller_gamma),
            Err(CertifyError::CertificateFailed {
                which: Check::Hinf { .. },
                ..
            })
        ));

        let mut fast = g.clone();
        fast.l[0] = [fast.l[0][0] * 10.0, fast.l[0][1] * 10.0];
        assert!(matches!(
            certify(&fast),
            Err(CertifyError::CertificateFailed { .. })
        ));

        let mut not_pd = g.clone();
        not_pd.x[0][0] = -1.0;
        assert!(matches!(
            certify(&not_pd),
            Err(CertifyError::CertificateFailed {
                which: Check::LyapunovPositive,
                ..
            })
        ));
    }

    #[test]
    fn invalid_options_are_rejected_before_solving() {
        let (tyre, model) = setup(Surface::DryAsphalt);
        let base = DesignOptions::default();
        base.validate().unwrap();
        for bad in [
            DesignOptions { u: -1.0, ..base },
            DesignOptions {
                u: f64::NAN,
                ..base
            },
            DesignOptions {
                h_scale: f64::INFINITY,
                ..base
            },
            DesignOptions { e: -0.1, ..base },
            DesignOptions {
                margin: 0.0,
                ..base
            },
            DesignOptions {
                pole_radius: 0.0,
                ..base
            },
            DesignOptions {
                pole_center: 10.0,
                ..base
            },
            DesignOptions {
                pole_center: -20.0,
                ..base
            },
            DesignOptions {
                eps1_max: 0.0,
                ..base
            },
            DesignOptions {
                max_iter: 0,
                ..base
            },
        ] {
            assert!(
                matches!(
                    design(&model, &tyre, &bad),
                    Err(DesignError::Certify(CertifyError::InvalidOptions { .. }))
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn broken_models_are_model_errors() {
        let (tyre, mut model) = setup(Surface::DryAsphalt);
        model.bounds.fv_max = f64::NAN;
        assert!(matches!(
            design(&model, &tyre, &DesignOptions::default()),
            Err(DesignError::Certify(CertifyError::Model(_)))
        ));
        let (tyre, mut model) = setup(Surface::DryAsphalt);
        model.vehicle.mass_kg = -1.0;
        assert!(matches!(
            design(&model, &tyre, &DesignOptions::default()),
            Err(DesignError::Certify(CertifyError::Model(_)))
        ));
    }

    /// With the disk, the gains stay within what a 100 Hz loop can integrate.
    #[test]
    fn pole_region_bounds_the_gains() {
        let (tyre, model) = setup(Surface::DryAsphalt);
        let options = DesignOptions::default();
        let g = design(&model, &tyre, &options).unwrap();
        for (i, l) in g.l.iter().enumerate() {
            // a22 − l2 is a pole, so l2 < a22 + 2r.
            assert!(l[1] < model.a[i][(1, 1)] + 2.0 * options.pole_radius);
            assert!(l[1] > model.a[i][(1, 1)]);
        }
    }

    /// Every preset road (and a Pacejka tyre) gives a certified design with the defaults.
    #[test]
    fn every_preset_surface_designs_and_certifies() {
        let mut tyres: Vec<Tyre> = Surface::ALL.iter().map(|s| Tyre::from(*s)).collect();
        tyres.push(Tyre::Pacejka(crate::tyre::Pacejka::default()));
        for tyre in tyres {
            let model =
                TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()).unwrap();
            let g = design(&model, &tyre, &DesignOptions::default())
                .unwrap_or_else(|e| panic!("{tyre:?}: {e}"));
            assert_eq!(certify(&g).unwrap(), g.certificate, "{tyre:?}");
            assert!(
                g.gamma > 1.0 && g.gamma < 1e3,
                "{tyre:?}: gamma {}",
                g.gamma
            );
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(12))]
        /// Whatever the (valid) options, a design either comes with a certificate that holds
        /// on recomputation, or is a typed error; it never panics.
        #[test]
        fn designs_are_certified_or_typed_errors(
            u in proptest::prop_oneof![proptest::strategy::Just(0.0), 0.0f64..0.05, 1.0f64..1e4],
            radius in 5.0f64..2000.0,
            extra_center in 0.0f64..200.0,
            h_scale in 0.0f64..0.5,
            margin in 1e-6f64..1e-2,
        ) {
            let (tyre, model) = setup(Surface::WetAsphalt);
            let options = DesignOptions {
                u,
                h_scale,
                pole_radius: radius,
                pole_center: -(radius + extra_center),
                margin,
                ..DesignOptions::default()
            };
            match design(&model, &tyre, &options) {
                Ok(g) => {
                    let again = certify(&g).unwrap();
                    proptest::prop_assert_eq!(&again, &g.certificate);
                    proptest::prop_assert!(g.certificate.lmi_max_eigenvalues.iter().all(|e| *e < 0.0));
                }
                Err(
                    DesignError::Infeasible { .. }
                    | DesignError::Inaccurate { .. }
                    | DesignError::SolverFailed { .. }
                    | DesignError::Certify(CertifyError::CertificateFailed { .. }),
                ) => {}
                Err(e) => proptest::prop_assert!(false, "unexpected error {e}"),
            }
        }
    }

    /// The shipped systemd/gains.toml is what the design gives for the inputs it records (what
    /// `estimatord design --config systemd/estimatord.toml` writes), whatever
    /// OPENBLAS_NUM_THREADS is: the design pins OpenBLAS to one thread. Bit for bit only on the
    /// CPU family it was made on: OpenBLAS picks its kernels by CPU, and the optimum's X and L
    /// are one point of a flat set (on an AMD EPYC, γ agreed to 2e-7 while l2 of rule 1 was
    /// 88.47 against the shipped 86.51, both certified). So γ must agree closely, X and L to
    /// within that set's spread, and the shipped file must certify and be written as shipped.
    /// Regenerate the file when this fails after an intended change.
    #[test]
    fn design_reproduces_the_shipped_gains() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../systemd/gains.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let shipped = Gains::from_toml_str(&text, path).unwrap();
        let body: String = text
            .split_inclusive('\n')
            .skip_while(|line| line.starts_with('#'))
            .collect();
        assert_eq!(shipped.to_toml_string().unwrap(), body);
        crate::design::certify(&shipped).unwrap();

        let model = TsModel::new(&shipped.tyre, shipped.vehicle, shipped.envelope).unwrap();
        let options = DesignOptions::from_settings(&shipped.settings);
        let g = design(&model, &shipped.tyre, &options).unwrap();
        assert!(
            (g.gamma - 20.1386).abs() < 1e-4,
            "gamma {} (paper set-up, dry asphalt)",
            g.gamma
        );
        assert!(
            (g.gamma - shipped.gamma).abs() < 1e-6 * shipped.gamma,
            "gamma {} against the shipped {}",
            g.gamma,
            shipped.gamma
        );
        // Entry by entry (the largest spread seen was 2.3 %, on l2 of rule 1).
        let close = |a: &[f64], b: &[f64], spread: f64| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= spread * y.abs())
        };
        assert!(
            close(g.x.as_flattened(), shipped.x.as_flattened(), 0.05),
            "X {:?} against the shipped {:?}",
            g.x,
            shipped.x
        );
        assert!(
            close(g.l.as_flattened(), shipped.l.as_flattened(), 0.05),
            "L {:?} against the shipped {:?}",
            g.l,
            shipped.l
        );
        assert_eq!(
            (g.envelope, g.bounds, g.vehicle, g.settings),
            (
                shipped.envelope,
                shipped.bounds,
                shipped.vehicle,
                shipped.settings
            )
        );
        // Twice in one process gives the same bits.
        assert_eq!(design(&model, &shipped.tyre, &options).unwrap(), g);
    }

    /// γ of the two paper scenarios with the default options.
    #[test]
    fn paper_scenarios_gamma() {
        for (surface, gamma) in [
            (Surface::DryAsphalt, 20.1386),
            (Surface::WetCobblestone, 24.0492),
        ] {
            let (tyre, model) = setup(surface);
            let g = design(&model, &tyre, &DesignOptions::default()).unwrap();
            // Relative: the last digits move with OpenBLAS's kernels (24.04932 on an AMD EPYC).
            assert!(
                (g.gamma - gamma).abs() < 1e-5 * gamma,
                "{surface:?}: gamma {}",
                g.gamma
            );
        }
    }
}
