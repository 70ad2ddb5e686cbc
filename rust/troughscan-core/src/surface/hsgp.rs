//! Dense algebra of a reduced-rank Gaussian process on binned data (Solin & Särkkä 2020; the
//! Hilbert-space approximation of Riutort-Mayol et al. 2023).
//!
//! The model: cell values `v_c` (the cell means) with `v_c = φ(c)ᵀ β + ε_c`,
//! `ε_c ~ N(0, s / n_c)` (`s` the noise variance, `n_c` the cell's kept points), and weights
//! `β ~ N(0, diag(λ))`. The basis is separable: `φ(c) = φ_y(y_i) ⊗ φ_z(z_j)` for the cell
//! `c = (i, j)` of a regular grid, basis index `k = α·b + β'` (y slowest) with `a` functions of y
//! and `b` of z. The caller selects any subset of the `a·b` products.
//!
//! With `G₀ = Σ_c n_c φφᵀ`, `r₀ = Σ_c n_c v_c φ`, `q₀ = Σ_c n_c v_c²` (which do not depend on the
//! kernel: [`separable_gram`] computes them once), the posterior precision is
//! `A = diag(1/λ) + G₀/s`, the posterior mean `μ = A⁻¹ r₀/s`, and the exact log marginal
//! likelihood of the cell values is
//!
//! `log p = −½ q₀/s + ½ μᵀr₀/s − ½ Σ log λ − ½ log|A| + ½ Σ log n_c − ½ N log s − ½ N log 2π`
//!
//! (Woodbury and the matrix determinant lemma on `Φ diag(λ) Φᵀ + s W⁻¹`; N cells). Its gradient
//! ([`evidence`]) needs `diag(A⁻¹)`, from the inverse of the Cholesky factor:
//! `∂/∂λ_k = ½((A⁻¹)_kk + μ_k²)/λ_k² − ½/λ_k`, and
//! `∂/∂s = (½ q₀/s − μᵀr₀/s + ½ μᵀGμ + ½ tr(A⁻¹G) − ½ N)/s` with `G = G₀/s`,
//! `μᵀGμ = μᵀr₀/s − Σ μ_k²/λ_k`, `tr(A⁻¹G) = M − Σ (A⁻¹)_kk/λ_k`.
//!
//! Every reduction runs in a fixed order over fixed blocks: no result depends on the number of
//! threads.

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::BlockStructure;
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::prelude::*;
use faer::{Accum, Mat, MatRef, Side};
use rayon::prelude::*;

use crate::error::{CoreError, Stopped};
use crate::memory;

/// `(G₀, r₀, q₀)` of the separable basis: `phi_y` (`ny × a`), `phi_z` (`nz × b`), `weight` and
/// `value` (`ny·nz`, row-major `i·nz + j`): `G₀ = Σ w φφᵀ` (`a·b × a·b`), `r₀ = Σ w v φ`,
/// `q₀ = Σ w v²`.
///
/// Kronecker-separable assembly: for each row `i` of cells `Z_i = Φ_zᵀ diag(w_i) Φ_z` (`b × b`),
/// then `H = Pᵀ Q` with `P[i, (α, α')] = φ_y[i, α] φ_y[i, α']` and `Q[i, (β, β')] = Z_i[β, β']`,
/// one matrix product of `a² × ny` by `ny × b²`; `G₀[(α,β), (α',β')] = H[(α,α'), (β,β')]`.
/// Cost `O(ny·a²·b² + ny·nz·b²)`, never `O(cells · (a·b)²)`.
pub fn separable_gram(
    phi_y: MatRef<'_, f64>, phi_z: MatRef<'_, f64>, weight: &[f64], value: &[f64],
) -> Result<(Mat<f64>, Vec<f64>, f64), CoreError> {
    let (ny, a) = (phi_y.nrows(), phi_y.ncols());
    let (nz, b) = (phi_z.nrows(), phi_z.ncols());
    if weight.len() != ny * nz || value.len() != ny * nz {
        return Err(CoreError::invalid("weight", format!("expected {} = {ny} × {nz} cells", ny * nz)));
    }
    if weight.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
        return Err(CoreError::invalid("weight", "weights must be finite and non-negative"));
    }
    if value.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::invalid("value", "contains NaN or inf"));
    }
    let m = a * b;
    memory::check(
        memory::bytes_of::<f64>(m * m) * 2 + memory::bytes_of::<f64>(ny * (a * a + b * b)),
        "the Gram matrix",
    )?;
    // Per row of cells: Z_i (b×b, row-major) and t_i = Φ_zᵀ (w_i ∘ v_i) (b), and q.
    let rows: Vec<(Vec<f64>, Vec<f64>, f64)> = (0..ny)
        .into_par_iter()
        .map(|i| {
            let w = &weight[i * nz..(i + 1) * nz];
            let v = &value[i * nz..(i + 1) * nz];
            let scaled = Mat::<f64>::from_fn(nz, b, |j, beta| w[j] * phi_z[(j, beta)]);
            let mut zi = Mat::<f64>::zeros(b, b);
            matmul(zi.as_mut(), Accum::Replace, phi_z.transpose(), scaled.as_ref(), 1.0, Par::Seq);
            let mut t = vec![0.0; b];
            let mut q = 0.0;
            for j in 0..nz {
                let wv = w[j] * v[j];
                q += wv * v[j];
                if wv != 0.0 {
                    for (beta, tb) in t.iter_mut().enumerate() {
                        *tb += wv * phi_z[(j, beta)];
                    }
                }
            }
            let flat: Vec<f64> = (0..b * b).map(|k| zi[(k / b, k % b)]).collect();
            (flat, t, q)
        })
        .collect();
    let p = Mat::<f64>::from_fn(ny, a * a, |i, k| phi_y[(i, k / a)] * phi_y[(i, k % a)]);
    let qm = Mat::<f64>::from_fn(ny, b * b, |i, k| rows[i].0[k]);
    let mut h = Mat::<f64>::zeros(a * a, b * b);
    matmul(h.as_mut(), Accum::Replace, p.transpose(), qm.as_ref(), 1.0, Par::rayon(0));
    drop(p);
    drop(qm);
    let g = Mat::<f64>::from_fn(m, m, |r, c| {
        let (al, be) = (r / b, r % b);
        let (al2, be2) = (c / b, c % b);
        h[(al * a + al2, be * b + be2)]
    });
    let mut r0 = vec![0.0; m];
    let mut q0 = 0.0;
    for (i, (_, t, q)) in rows.iter().enumerate() {
        q0 += q;
        for al in 0..a {
            let pa = phi_y[(i, al)];
            if pa != 0.0 {
                for be in 0..b {
                    r0[al * b + be] += pa * t[be];
                }
            }
        }
    }
    Ok((g, r0, q0))
}

/// The posterior of the weights: `A = diag(1/λ) + G₀/s`, its lower Cholesky factor `L`, the inverse
/// `L⁻¹` (so that `A⁻¹ = L⁻ᵀL⁻¹`), the mean `μ = A⁻¹ r₀/s` and `log|A|`.
pub struct Posterior {
    pub mean: Vec<f64>,
    pub inv_factor: Mat<f64>,
    pub log_det: f64,
}

fn check_model(g0: MatRef<'_, f64>, r0: &[f64], prior: &[f64], noise: f64) -> Result<usize, CoreError> {
    let m = g0.nrows();
    if g0.ncols() != m || r0.len() != m || prior.len() != m {
        return Err(CoreError::invalid(
            "prior",
            format!("Gram {}×{}, r {}, prior {}: sizes differ", m, g0.ncols(), r0.len(), prior.len()),
        ));
    }
    if prior.iter().any(|l| !(*l > 0.0 && l.is_finite())) {
        return Err(CoreError::invalid("prior", "prior variances must be positive and finite"));
    }
    if !(noise > 0.0 && noise.is_finite()) {
        return Err(CoreError::invalid("noise_var", format!("must be positive, got {noise}")));
    }
    Ok(m)
}

/// Factor the posterior precision (see [`Posterior`]).
pub fn posterior(g0: MatRef<'_, f64>, r0: &[f64], prior: &[f64], noise: f64) -> Result<Posterior, CoreError> {
    let m = check_model(g0, r0, prior, noise)?;
    memory::check(memory::bytes_of::<f64>(m * m) * 3, "the posterior factor")?;
    let a = Mat::<f64>::from_fn(m, m, |i, j| g0[(i, j)] / noise + if i == j { 1.0 / prior[i] } else { 0.0 });
    let llt = a.llt(Side::Lower).map_err(|_| {
        CoreError::NotConverged(Stopped {
            iterations: 0,
            fitness: f64::NAN,
            rmse: f64::NAN,
            reason: "the posterior precision of the surface weights is not positive definite (round-off: \
                     the basis is too large for the data's conditioning)"
                .to_string(),
        })
    })?;
    let l = llt.L();
    let log_det = 2.0 * (0..m).map(|k| l[(k, k)].ln()).sum::<f64>();
    let rhs = Mat::<f64>::from_fn(m, 1, |i, _| r0[i] / noise);
    let mu = llt.solve(rhs.as_ref());
    let mut inv = Mat::<f64>::zeros(m, m);
    invert_lower_triangular(inv.as_mut(), l, Par::rayon(0));
    Ok(Posterior { mean: (0..m).map(|i| mu[(i, 0)]).collect(), inv_factor: inv, log_det })
}

/// The log marginal likelihood of the cell values and its gradient.
pub struct Evidence {
    pub log_likelihood: f64,
    /// `∂ log p / ∂λ_k`.
    pub d_prior: Vec<f64>,
    /// `∂ log p / ∂s`.
    pub d_noise: f64,
}

/// [`Evidence`] of the model (see the module doc); `n_cells` cells, `sum_log_n = Σ log n_c`.
pub fn evidence(
    g0: MatRef<'_, f64>, r0: &[f64], q0: f64, n_cells: usize, sum_log_n: f64, prior: &[f64], noise: f64,
) -> Result<Evidence, CoreError> {
    let post = posterior(g0, r0, prior, noise)?;
    Ok(evidence_of(&post, r0, q0, n_cells, sum_log_n, prior, noise))
}

/// [`Evidence`] from the posterior of `prior` and `noise` (see [`posterior`]).
pub fn evidence_of(
    post: &Posterior, r0: &[f64], q0: f64, n_cells: usize, sum_log_n: f64, prior: &[f64], noise: f64,
) -> Evidence {
    let m = r0.len();
    let inv = post.inv_factor.as_ref();
    // diag(A⁻¹)_k = Σ_i (L⁻¹)_ik², columns in parallel (each sum in a fixed order).
    let diag: Vec<f64> = (0..m).into_par_iter().map(|k| (k..m).map(|i| inv[(i, k)] * inv[(i, k)]).sum()).collect();
    let mu = &post.mean;
    let mr: f64 = mu.iter().zip(r0).map(|(x, y)| x * y).sum::<f64>() / noise;
    let n = n_cells as f64;
    let ll = -0.5 * q0 / noise + 0.5 * mr - 0.5 * prior.iter().map(|l| l.ln()).sum::<f64>() - 0.5 * post.log_det
        + 0.5 * sum_log_n
        - 0.5 * n * noise.ln()
        - 0.5 * n * (2.0 * std::f64::consts::PI).ln();
    let d_prior: Vec<f64> =
        (0..m).map(|k| 0.5 * (diag[k] + mu[k] * mu[k]) / (prior[k] * prior[k]) - 0.5 / prior[k]).collect();
    let mu_l: f64 = (0..m).map(|k| mu[k] * mu[k] / prior[k]).sum();
    let d_l: f64 = (0..m).map(|k| diag[k] / prior[k]).sum();
    let mgm = mr - mu_l;
    let tr = m as f64 - d_l;
    let d_noise = (0.5 * q0 / noise - mr + 0.5 * mgm + 0.5 * tr - 0.5 * n) / noise;
    Evidence { log_likelihood: ll, d_prior, d_noise }
}

/// [`evidence`] and the Fisher information of the cell values (the expected Hessian of
/// `−log p`) in the parameters `θ` of the prior and the log noise variance `τ = log s`:
/// `(p + 1) × (p + 1)`, `τ` last, for `jac` = `∂λ/∂θ` as `p × M` (row `j` the derivatives of
/// every prior variance in `θ_j`).
///
/// With `C = Φ Λ Φᵀ + S` the cells' covariance (`S = s W⁻¹`), `F_ij = ½ tr(C⁻¹ ∂_iC C⁻¹ ∂_jC)`,
/// and by Woodbury in the weights' space, with the full posterior covariance `A⁻¹ = L⁻ᵀ L⁻¹`:
/// - `∂C/∂λ_k = φ_k φ_kᵀ`: `F_{λ_k λ_l} = ½ B_kl²`, `B = ΦᵀC⁻¹Φ = Λ⁻¹ − Λ⁻¹A⁻¹Λ⁻¹`;
/// - `∂C/∂τ = S`: `F_{λ_k τ} = ½ (A⁻¹_kk − Σ_i (A⁻¹_ki)²/λ_i)/λ_k²`, and
///   `F_ττ = ½ (N − M + Σ_kl (A⁻¹_kl)²/(λ_k λ_l))`;
///
/// then `F_θθ = J F_λλ Jᵀ` and `F_θτ = J F_λτ`. Cost: one more triangular product (`M³/3`) than
/// [`evidence`], and `O(M² p)`. Sums in a fixed order: independent of the number of threads.
#[allow(clippy::too_many_arguments)]
pub fn evidence_fisher(
    g0: MatRef<'_, f64>, r0: &[f64], q0: f64, n_cells: usize, sum_log_n: f64, prior: &[f64], noise: f64,
    jac: MatRef<'_, f64>,
) -> Result<(Evidence, Mat<f64>), CoreError> {
    let m = r0.len();
    if jac.ncols() != m {
        return Err(CoreError::invalid(
            "jacobian",
            format!("expected {m} columns (one per prior variance), got {}", jac.ncols()),
        ));
    }
    if (0..jac.nrows()).any(|j| (0..m).any(|k| !jac[(j, k)].is_finite())) {
        return Err(CoreError::invalid("jacobian", "contains NaN or inf"));
    }
    memory::check(memory::bytes_of::<f64>(m * m) * 4, "the Fisher information")?;
    let post = posterior(g0, r0, prior, noise)?;
    let ev = evidence_of(&post, r0, q0, n_cells, sum_log_n, prior, noise);
    // A⁻¹ = L⁻ᵀ L⁻¹: its lower triangle (each column's part below the diagonal read whole).
    let inv = post.inv_factor.as_ref();
    let mut cov = Mat::<f64>::zeros(m, m);
    faer::linalg::matmul::triangular::matmul(
        cov.as_mut(),
        BlockStructure::TriangularLower,
        Accum::Replace,
        inv.transpose(),
        BlockStructure::TriangularUpper,
        inv,
        BlockStructure::TriangularLower,
        1.0,
        Par::rayon(0),
    );
    let p = jac.nrows();
    let cov = cov.as_ref();
    let ip: Vec<f64> = prior.iter().map(|l| 1.0 / l).collect();
    // Jᵀ row-major (M × p): the p derivatives of each prior variance side by side.
    let jt: Vec<f64> = (0..m).flat_map(|i| (0..p).map(move |j| jac[(j, i)])).collect();
    // Over the lower triangle, each entry (i, k), i ≥ k, once, into both of its columns: per
    // column k, (F_λλ Jᵀ)_k (p values), then Σ_i A⁻¹_ik²/λ_i; and Σ_kl A⁻¹_kl²/(λ_k λ_l). Fixed
    // blocks of columns, each into its own sums, added in block order.
    let w = p + 1;
    let blocks: Vec<(Vec<f64>, f64)> = (0..m.div_ceil(FISHER_COLUMNS))
        .into_par_iter()
        .map(|blk| {
            let mut acc = vec![0.0; m * w];
            let mut tt = 0.0;
            for k in blk * FISHER_COLUMNS..((blk + 1) * FISHER_COLUMNS).min(m) {
                let col = cov.col(k);
                let jk = &jt[k * p..(k + 1) * p];
                let mut own = vec![0.0; w];
                // the diagonal: B_kk = 1/λ_k − A⁻¹_kk/λ_k²
                let a = col[k];
                let b = ip[k] - a * ip[k] * ip[k];
                for (o, &d) in own.iter_mut().zip(jk) {
                    *o += 0.5 * b * b * d;
                }
                own[p] += a * a * ip[k];
                tt += a * a * ip[k] * ip[k];
                for i in k + 1..m {
                    let a = col[i];
                    let a2 = a * a;
                    let half_b2 = 0.5 * a2 * (ip[i] * ip[k]) * (ip[i] * ip[k]);
                    let ji = &jt[i * p..(i + 1) * p];
                    for (o, &d) in own.iter_mut().zip(ji) {
                        *o += half_b2 * d;
                    }
                    own[p] += a2 * ip[i];
                    let other = &mut acc[i * w..(i + 1) * w];
                    for (o, &d) in other.iter_mut().zip(jk) {
                        *o += half_b2 * d;
                    }
                    other[p] += a2 * ip[k];
                    tt += 2.0 * a2 * ip[i] * ip[k];
                }
                for (o, x) in acc[k * w..(k + 1) * w].iter_mut().zip(own) {
                    *o += x;
                }
            }
            (acc, tt)
        })
        .collect();
    let mut sums = vec![0.0; m * w];
    let mut sum_tt = 0.0;
    for (acc, tt) in &blocks {
        for (s, x) in sums.iter_mut().zip(acc) {
            *s += x;
        }
        sum_tt += tt;
    }
    let columns: Vec<(&[f64], f64)> = (0..m)
        .map(|k| {
            let c = &sums[k * w..(k + 1) * w];
            (&c[..p], 0.5 * (cov[(k, k)] - c[p]) * ip[k] * ip[k])
        })
        .collect();
    let mut fisher = Mat::<f64>::zeros(p + 1, p + 1);
    for (k, (fj, ft)) in columns.iter().enumerate() {
        for a in 0..p {
            let ja = jt[k * p + a];
            for (b, f) in fj.iter().enumerate() {
                fisher[(a, b)] += ja * f;
            }
            fisher[(a, p)] += ja * ft;
        }
    }
    for a in 0..p {
        fisher[(p, a)] = fisher[(a, p)];
    }
    fisher[(p, p)] = 0.5 * (n_cells as f64 - m as f64 + sum_tt);
    Ok((ev, fisher))
}

/// Columns of the posterior covariance per task of [`evidence_fisher`]'s sums.
const FISHER_COLUMNS: usize = 64;

/// Rows of [`separable_variance`]'s functional matrix handled per block.
const BLOCK: usize = 32;

/// `var[i, j] = Σ_k (Σ_{α,β} R[k, α·b + β] φ_y[i, α] φ_z[j, β])²` (`ny·nz`, row-major): the
/// variance of the separable field `Σ β_{αβ} φ_y(y_i) φ_z(z_j)` on a grid when `R = L⁻¹` (any
/// derivative basis in place of `φ_y` or `φ_z` gives the variance of that derivative). For each
/// row `k`, `Φ_y R_k Φ_zᵀ` with `R_k` the row as an `a × b` matrix: two matrix products, blocks
/// of [`BLOCK`] rows summed in order.
pub fn separable_variance(
    r: MatRef<'_, f64>, phi_y: MatRef<'_, f64>, phi_z: MatRef<'_, f64>,
) -> Result<Vec<f64>, CoreError> {
    let (ny, a) = (phi_y.nrows(), phi_y.ncols());
    let (nz, b) = (phi_z.nrows(), phi_z.ncols());
    if r.ncols() != a * b {
        return Err(CoreError::invalid("factor", format!("expected {} columns (a·b), got {}", a * b, r.ncols())));
    }
    let k_rows = r.nrows();
    memory::check(
        memory::bytes_of::<f64>(BLOCK * a * nz + ny * nz) * (rayon::current_num_threads() as u128 + 2),
        "the grid variance",
    )?;
    let blocks: Vec<usize> = (0..k_rows.div_ceil(BLOCK)).collect();
    let parts: Vec<Vec<f64>> = blocks
        .into_par_iter()
        .map(|blk| {
            let k0 = blk * BLOCK;
            let k1 = (k0 + BLOCK).min(k_rows);
            let c = k1 - k0;
            // T: (c·a) × b, row (k, α) = R[k, α·b .. α·b + b].
            let t = Mat::<f64>::from_fn(c * a, b, |row, be| r[(k0 + row / a, (row % a) * b + be)]);
            let mut u = Mat::<f64>::zeros(c * a, nz);
            matmul(u.as_mut(), Accum::Replace, t.as_ref(), phi_z.transpose(), 1.0, Par::Seq);
            let mut acc = vec![0.0; ny * nz];
            let mut v = Mat::<f64>::zeros(ny, nz);
            for kk in 0..c {
                let uk = u.as_ref().subrows(kk * a, a);
                matmul(v.as_mut(), Accum::Replace, phi_y, uk, 1.0, Par::Seq);
                for i in 0..ny {
                    for j in 0..nz {
                        let x = v[(i, j)];
                        acc[i * nz + j] += x * x;
                    }
                }
            }
            acc
        })
        .collect();
    let mut out = vec![0.0; ny * nz];
    for p in &parts {
        for (o, x) in out.iter_mut().zip(p) {
            *o += x;
        }
    }
    Ok(out)
}

/// Posterior samples per task of [`posterior_samples`] (each row of the factor is read once per task).
const SAMPLES_PER_TASK: usize = 8;

/// Posterior samples of the weights, `w_k = μ + Fᵀ ε_k` for each row `ε_k` of `eps` (`n × M`, row
/// major; `F` = `factor`, `M × M`, row major, the inverse Cholesky factor of the posterior precision,
/// so that `Cov w = Fᵀ F = A⁻¹`). Each sample is summed over the rows of `F` in order, `M` terms a
/// weight, whatever the number of samples or threads: sample `k` does not depend on the others (a
/// longer draw starts with the same samples). A lower-triangular `F` (the usual case) is walked
/// over its lower triangle only: the terms skipped are exact zeros, so the sums are the same.
pub fn posterior_samples(mean: &[f64], factor: MatRef<'_, f64>, eps: &[f64]) -> Result<Vec<f64>, CoreError> {
    let m = mean.len();
    if factor.nrows() != m || factor.ncols() != m {
        return Err(CoreError::invalid(
            "factor",
            format!("expected {m} × {m}, got {} × {}", factor.nrows(), factor.ncols()),
        ));
    }
    if eps.len() % m.max(1) != 0 {
        return Err(CoreError::invalid("eps", format!("expected rows of {m} values")));
    }
    let n = eps.len().checked_div(m).unwrap_or(0);
    memory::check(memory::bytes_of::<f64>(n * m), "the posterior samples")?;
    let lower = (0..m).into_par_iter().all(|i| (i + 1..m).all(|j| factor[(i, j)] == 0.0));
    let mut out = vec![0.0; n * m];
    out.par_chunks_mut(SAMPLES_PER_TASK * m.max(1)).enumerate().for_each(|(t, block)| {
        let k0 = t * SAMPLES_PER_TASK;
        for w in block.chunks_mut(m) {
            w.copy_from_slice(mean);
        }
        let mut row = vec![0.0; m];
        for i in 0..m {
            let end = if lower { i + 1 } else { m };
            for (j, x) in row[..end].iter_mut().enumerate() {
                *x = factor[(i, j)];
            }
            for (kk, w) in block.chunks_mut(m).enumerate() {
                let e = eps[(k0 + kk) * m + i];
                for (wj, &fj) in w[..end].iter_mut().zip(&row[..end]) {
                    *wj += fj * e;
                }
            }
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::DenseSolveCore;

    fn basis(n: usize, m: usize, phase: f64) -> Mat<f64> {
        Mat::from_fn(n, m, |i, k| ((k + 1) as f64 * (i as f64 * 0.37 + phase)).sin())
    }

    #[test]
    fn gram_matches_direct_sum() {
        let (ny, nz, a, b) = (5, 7, 3, 4);
        let py = basis(ny, a, 0.1);
        let pz = basis(nz, b, 0.7);
        let w: Vec<f64> = (0..ny * nz).map(|c| 1.0 + (c % 3) as f64).collect();
        let v: Vec<f64> = (0..ny * nz).map(|c| (c as f64 * 0.3).cos()).collect();
        let (g, r, q) = separable_gram(py.as_ref(), pz.as_ref(), &w, &v).unwrap();
        let m = a * b;
        for k1 in 0..m {
            let mut rr = 0.0;
            for i in 0..ny {
                for j in 0..nz {
                    rr += w[i * nz + j] * v[i * nz + j] * py[(i, k1 / b)] * pz[(j, k1 % b)];
                }
            }
            assert!((rr - r[k1]).abs() < 1e-10);
            for k2 in 0..m {
                let mut s = 0.0;
                for i in 0..ny {
                    for j in 0..nz {
                        s += w[i * nz + j] * py[(i, k1 / b)] * pz[(j, k1 % b)] * py[(i, k2 / b)] * pz[(j, k2 % b)];
                    }
                }
                assert!((s - g[(k1, k2)]).abs() < 1e-10);
            }
        }
        let qq: f64 = (0..ny * nz).map(|c| w[c] * v[c] * v[c]).sum();
        assert!((q - qq).abs() < 1e-10);
    }

    #[test]
    fn evidence_gradient_matches_differences() {
        let (ny, nz, a, b) = (6, 8, 3, 3);
        let py = basis(ny, a, 0.2);
        let pz = basis(nz, b, 0.5);
        let w: Vec<f64> = (0..ny * nz).map(|c| 2.0 + (c % 4) as f64).collect();
        let v: Vec<f64> = (0..ny * nz).map(|c| (c as f64 * 0.7).sin()).collect();
        let (g, r, q) = separable_gram(py.as_ref(), pz.as_ref(), &w, &v).unwrap();
        let prior: Vec<f64> = (0..a * b).map(|k| 0.5 + 0.1 * k as f64).collect();
        let sl: f64 = w.iter().map(|x| x.ln()).sum();
        let e = evidence(g.as_ref(), &r, q, ny * nz, sl, &prior, 0.3).unwrap();
        // Central differences: error O(h²·third derivative), far below the tolerance.
        let h = 1e-5;
        for k in 0..a * b {
            let (mut p1, mut p2) = (prior.clone(), prior.clone());
            p1[k] += h;
            p2[k] -= h;
            let e1 = evidence(g.as_ref(), &r, q, ny * nz, sl, &p1, 0.3).unwrap();
            let e2 = evidence(g.as_ref(), &r, q, ny * nz, sl, &p2, 0.3).unwrap();
            let fd = (e1.log_likelihood - e2.log_likelihood) / (2.0 * h);
            assert!((fd - e.d_prior[k]).abs() < 1e-5 * (1.0 + fd.abs()), "{fd} {}", e.d_prior[k]);
        }
        let e1 = evidence(g.as_ref(), &r, q, ny * nz, sl, &prior, 0.3 + h).unwrap();
        let e2 = evidence(g.as_ref(), &r, q, ny * nz, sl, &prior, 0.3 - h).unwrap();
        let fd = (e1.log_likelihood - e2.log_likelihood) / (2.0 * h);
        assert!((fd - e.d_noise).abs() < 1e-5 * (1.0 + fd.abs()), "{fd} {}", e.d_noise);
    }

    #[test]
    fn fisher_matches_the_cells_covariance() {
        let (ny, nz, a, b) = (6, 8, 3, 3);
        let (py, pz) = (basis(ny, a, 0.2), basis(nz, b, 0.5));
        let w: Vec<f64> = (0..ny * nz).map(|c| 2.0 + (c % 4) as f64).collect();
        let v: Vec<f64> = (0..ny * nz).map(|c| (c as f64 * 0.7).sin()).collect();
        let (g, r, q) = separable_gram(py.as_ref(), pz.as_ref(), &w, &v).unwrap();
        let m = a * b;
        let prior: Vec<f64> = (0..m).map(|k| 0.5 + 0.1 * k as f64).collect();
        let s = 0.3;
        let p = 2;
        let jac = Mat::<f64>::from_fn(p, m, |j, k| ((j * 5 + k * 3) as f64 * 0.21).cos());
        let (e, f) = evidence_fisher(g.as_ref(), &r, q, ny * nz, 0.0, &prior, s, jac.as_ref()).unwrap();
        let e0 = evidence(g.as_ref(), &r, q, ny * nz, 0.0, &prior, s).unwrap();
        assert_eq!(e.log_likelihood, e0.log_likelihood);
        assert_eq!(e.d_prior, e0.d_prior);
        // The cells' covariance C = Φ Λ Φᵀ + S, S = s W⁻¹, and F = ½ tr(C⁻¹ ∂C C⁻¹ ∂C) directly.
        let n = ny * nz;
        let phi = Mat::<f64>::from_fn(n, m, |c, k| py[(c / nz, k / b)] * pz[(c % nz, k % b)]);
        let c = Mat::<f64>::from_fn(n, n, |i, j| {
            (0..m).map(|k| phi[(i, k)] * prior[k] * phi[(j, k)]).sum::<f64>() + if i == j { s / w[i] } else { 0.0 }
        });
        let ci = c.llt(Side::Lower).unwrap().inverse();
        let mut dc: Vec<Mat<f64>> = (0..p)
            .map(|j| Mat::from_fn(n, n, |i1, i2| (0..m).map(|k| jac[(j, k)] * phi[(i1, k)] * phi[(i2, k)]).sum()))
            .collect();
        dc.push(Mat::from_fn(n, n, |i1, i2| if i1 == i2 { s / w[i1] } else { 0.0 }));
        for x in 0..=p {
            for y in 0..=p {
                let prod = &ci * &dc[x] * &ci * &dc[y];
                let direct = 0.5 * (0..n).map(|i| prod[(i, i)]).sum::<f64>();
                assert!((direct - f[(x, y)]).abs() < 1e-9 * (1.0 + direct.abs()), "F[{x},{y}] {direct} {}", f[(x, y)]);
            }
        }
        assert!(evidence_fisher(g.as_ref(), &r, q, n, 0.0, &prior, s, jac.as_ref().subcols(0, m - 1)).is_err());
    }

    #[test]
    fn variance_matches_direct() {
        let (ny, nz, a, b) = (4, 5, 3, 2);
        let py = basis(ny, a, 0.3);
        let pz = basis(nz, b, 0.9);
        let r = Mat::<f64>::from_fn(40, a * b, |i, k| ((i * 7 + k * 3) as f64).cos());
        let var = separable_variance(r.as_ref(), py.as_ref(), pz.as_ref()).unwrap();
        for i in 0..ny {
            for j in 0..nz {
                let mut s = 0.0;
                for k in 0..40 {
                    let mut x = 0.0;
                    for c in 0..a * b {
                        x += r[(k, c)] * py[(i, c / b)] * pz[(j, c % b)];
                    }
                    s += x * x;
                }
                assert!((s - var[i * nz + j]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn posterior_samples_are_the_mean_plus_the_factor_transposed_times_each_draw() {
        let m = 37;
        let f =
            Mat::<f64>::from_fn(m, m, |i, j| if j <= i { ((i * 7 + j * 3) as f64 * 0.11).sin() + 0.5 } else { 0.0 });
        let mean: Vec<f64> = (0..m).map(|i| (i as f64 * 0.3).cos()).collect();
        let n = 19; // not a multiple of the task size
        let eps: Vec<f64> = (0..n * m).map(|q| ((q * 13 % 101) as f64 / 50.0) - 1.0).collect();
        let w = posterior_samples(&mean, f.as_ref(), &eps).unwrap();
        for k in 0..n {
            for j in 0..m {
                let direct: f64 = mean[j] + (0..m).map(|i| f[(i, j)] * eps[k * m + i]).sum::<f64>();
                assert!((w[k * m + j] - direct).abs() < 1e-12, "sample {k} weight {j}");
            }
        }
        // a sample does not depend on the others drawn with it
        let first = posterior_samples(&mean, f.as_ref(), &eps[..3 * m]).unwrap();
        assert_eq!(first[..], w[..3 * m]);
        let last = posterior_samples(&mean, f.as_ref(), &eps[(n - 1) * m..]).unwrap();
        assert_eq!(last[..], w[(n - 1) * m..]);
        // a full factor walks every row whole: the same sums as with its zeros skipped
        let mut full = f.clone();
        full[(0, m - 1)] = 1e-300;
        let wf = posterior_samples(&mean, full.as_ref(), &eps).unwrap();
        assert!((wf[m - 1] - w[m - 1]).abs() < 1e-250);
        assert!(posterior_samples(&mean, f.as_ref(), &eps[..m + 1]).is_err());
    }
}
