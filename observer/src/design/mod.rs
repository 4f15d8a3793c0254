//! The H∞ observer design of Section III (LMIs (24), optimisation (25)) on clarabel's PSD cone.
//!
//! # The problem
//!
//! For the error `e = x − x̂` of the fuzzy observer (16), find `X = Xᵀ > 0`, `Y_i` (2×1),
//! `ε1, ε2 > 0` and `ρ = γ²` minimising ρ subject to, for each rule i = 1..4,
//!
//! ```text
//! [ Θ_i  X B1  −Y_i   X     X B2   X      X H  ]   e    (2)
//! [  *   Λ      0     0     0      0      0    ]   w    (1)  friction uncertainty Δμ
//! [  *   *     −ρ     0     0      0      0    ]   n    (1)  wheel-speed noise
//! [  *   *      *    −ρI    0      0      0    ] < 0   w̄ (2)  ΔA_i x, through the identity
//! [  *   *      *     *    −ρ      0      0    ]   ñ    (1)  brake-torque noise
//! [  *   *      *     *     *     −ε1 I   0    ]   Young (premise mismatch d)
//! [  *   *      *     *     *      *     −ε2   ]   Young (ΔB1 = H F E)
//!
//! Θ_i = A_iᵀX + X A_i − Cᵀ Y_iᵀ − Y_i C + ε1 U + C_zᵀ C_z,   Λ = −ρ + ε2 EᵀE,
//! ```
//!
//! a 10×10 symmetric matrix in the scalar sizes of this model (e 2, w 1, n 1, w̄ 2, ñ 1, then
//! 2 + 1 for the two Schur blocks). The gains are `L_i = X⁻¹ Y_i`.
//!
//! **The paper's `L_i = Y_i X⁻¹` is a typo.** It defines `Y_i = X L_i`, so `L_i = X⁻¹ Y_i`
//! (`Y_i X⁻¹` is not even defined: Y_i is 2×1 and X is 2×2).
//!
//! # Check (a): the ε terms
//!
//! The two Young inequalities behind (20) are
//! `eᵀX d + dᵀX e ≤ ε1⁻¹ eᵀXXe + ε1 dᵀd ≤ eᵀ(ε1⁻¹ XX + ε1 U)e` (using `dᵀd ≤ eᵀUe`) and
//! `2 eᵀX H F E w ≤ ε2⁻¹ eᵀXHHᵀXe + ε2 wᵀEᵀEw` (using `FᵀF ≤ I`). Both are instances of
//! `2aᵀb ≤ ε⁻¹aᵀa + ε bᵀb` for ε > 0, so Φ_i of (23) is right. Taking the Schur complement of
//! the two ε⁻¹ terms, `ε1⁻¹XX = X(ε1 I)⁻¹X` becomes the column `X` against `−ε1 I` and
//! `ε2⁻¹XHHᵀX` the column `XH` against `−ε2`, while `ε1 U` stays in Θ_i and `ε2 EᵀE` in Λ. Every
//! entry of (24) is then affine in (X, Y_i, ε1, ε2, ρ): with `Y_i = X L_i`,
//! `Ā_iᵀX + XĀ_i = A_iᵀX + XA_i − CᵀY_iᵀ − Y_iC`. So the printed LMI is consistent with the
//! inequalities it came from and is a genuine LMI. Test `schur_complement_matches_eq_23`
//! checks the equivalence numerically against Ψ_i of (23).
//!
//! # Defaults and what they neglect
//!
//! * `C_z = I`: the performance output is the whole error (v and ω).
//! * `ΔB1 = H F E` with `H = h_scale · B1` (0.1) and `E = e` (1): the friction-input gain is
//!   known to ±10 %.
//! * `U = u I` with **u = 0 by default. That neglects the premise-mismatch term
//!   `d = Σ (μ_i(ξ) − μ_i(ξ̂)) A_i x` completely.** The certificate then covers the error
//!   dynamics with the premises taken as known, not the observer that runs on estimated
//!   premises. An honest U (see [`honest_u`]) makes the LMI infeasible for this model: a pure
//!   v error is invisible to `C = [0 1]`, so the gains cannot touch the (1,1) entry of Θ_i
//!   (C zeroes the Y_i terms there). After the Schur complement of the ε1 block a necessary
//!   condition is `2 A_i[0,0] x11 + 1 + ε1 u + x11²/ε1 < 0`; the best ε1 turns it into
//!   `−2 g f_v,min x11 + 2 √u x11 + 1 < 0`, so feasibility needs the Lipschitz constant √u below
//!   `g f_v,min` (0.135 1/s on dry asphalt, against a sampled √u of 656 1/s). Test
//!   `u_feasibility_limit_is_g_fv_min` shows the limit is sharp.
//! * With u = 0, ε1 only ever helps (the `−ε1 I` block costs nothing), so the infimum is at
//!   ε1 → ∞ and is not attained. ε1 is therefore capped at [`DesignOptions::eps1_max`]; at the
//!   cap the neglected remainder `XX/ε1` is tiny against `C_zᵀC_z = I`.
//!
//! # Pole region (D-stability)
//!
//! Minimising γ alone leaves the gains free: equally optimal L_i range from moderate to
//! thousands of 1/s, too fast for a 100 Hz–1 kHz loop. So every rule also satisfies the disk
//! LMI with the same X (centre `c = −q`, radius r):
//!
//! ```text
//! [ −r X            q X + X A_i − Y_i C ]
//! [ q X + A_iᵀX − CᵀY_iᵀ       −r X     ]  < 0.
//! ```
//!
//! Derivation: the eigenvalues of `Ā = A_i − L_i C` lie in the open disk iff those of
//! `M = (Ā + qI)/r` lie in the open unit disk iff there is `X > 0` with `MᵀXM − X < 0` (the
//! discrete Lyapunov inequality for `V = eᵀXe`). Its Schur complement is
//! `[[−X, MᵀX], [XM, −X]] < 0`; multiplying by r and swapping the two block rows and columns
//! (a congruence) gives the matrix above, with `XĀ = X A_i − Y_i C` affine in the variables.
//!
//! The default disk has centre −50 1/s and radius 50 1/s: every error pole has
//! `|λ| < 100 1/s` and real part < 0. Under forward Euler at 100 Hz that disk maps to the disk
//! of centre 0.5 and radius 0.5 in the z-plane, well inside the unit circle (at 1 kHz it is a
//! small disk near z = 1), so the gains can run at any rate in that band. The disk cannot make
//! the v error faster: `A_i − L_i C` is upper triangular with the fixed eigenvalue
//! `A_i[0,0] = −g f_v` (v is only detectable, not observable, through C = [0 1]).
//!
//! The disk bounds the gains but does not make them unique: only one rule's LMI (24) is
//! active at the optimum, and the others keep slack, so the optimal face still holds a range of
//! L_i. The interior-point method returns a deterministic point of it (same inputs, same
//! gains), but that point depends on solver internals: on dry asphalt with the default disk
//! l2 is 70–100 1/s, with a 5000 1/s disk it is about 400 1/s at the same γ (20.14). It even
//! depends on the last bits of the BLAS results: with OpenBLAS on two threads l2 of rule 1 was
//! 85.04 1/s, on one 86.51 1/s. The solve therefore pins OpenBLAS to one thread
//! (`openblas_link::pin_single_thread`), so `estimatord design` reproduces the shipped
//! systemd/gains.toml byte for byte whatever `OPENBLAS_NUM_THREADS` is, on the same CPU
//! family. OpenBLAS picks its kernels by CPU: on an AMD EPYC γ agreed to 2e-7 and l2 of rule 1
//! was 88.47 against the shipped 86.51, both certified.
//!
//! # Numerics
//!
//! Strict inequalities become `≤ −δ I` (and `X ≥ δ I`) with δ = [`DesignOptions::margin`];
//! δ is measured against `C_zᵀC_z = I`, which fixes the scale of X. clarabel equilibrates the
//! rows itself, which copes with the O(10–50) entries of A_i and B1. For u > 1 the ε1 pair is
//! rescaled (see `Problem::build`); chordal decomposition is off, since the cones are small
//! and dense and the decomposed problem failed to certify the zero-slip infeasibility. Only
//! clarabel's `SolverStatus::Solved` is accepted. The certificate of every returned design is
//! recomputed here with nalgebra from the stored X, L_i (so `Y_i = X L_i`), ε1, ε2 and
//! `ρ = γ²`, not read from the solver.
//!
//! # Layout
//!
//! * `certificate`: [`DesignOptions`], the matrices of (24) and of the disks
//!   ([`lmi_matrices`], [`pole_region_matrices`]) and [`certify`], which rechecks a gains file
//!   from its own numbers. nalgebra only, always built: [`Gains::validate`](crate::Gains::validate)
//!   runs it on every load, so a hand-edited L is refused by the daemon too.
//! * `sdp` (feature `design`): the conic program in clarabel's form and its solve,
//!   [`design`] / [`design_detailed`].
//! * `mismatch`: the premise-mismatch bound [`honest_u`].

mod certificate;
mod mismatch;
#[cfg(feature = "design")]
mod sdp;

pub use certificate::{
    CertifyError, Check, DesignOptions, LMI_SIZE, certify, lmi_matrices, pole_region_matrices,
};
pub use mismatch::honest_u;
#[cfg(feature = "design")]
pub use sdp::{Design, DesignError, design, design_detailed};
