//! Our own SMO solver for the binary C-SVC dual (ALGORITHMS.md §8.1), a line-by-line port of
//! LIBSVM 3.x `Solver::Solve` for `-s 0`: second-order working-set selection (WSS2 of Fan, Chen &
//! Lin 2005), the stopping rule `Gmax + Gmax2 < ε`, shrinking with LIBSVM's `do_shrinking`,
//! `be_shrunk`, the one-time unshrink at `10ε` and `reconstruct_gradient`, LIBSVM's analytic
//! two-variable update with its clipping order, and `calculate_rho`.
//!
//! Kernel columns Q_i = y_i y_t K(x_i, x_t) are kept in a least-recently-used cache of `f32`
//! values (LIBSVM's `Qfloat`), computed only over the active prefix and extended when the active
//! set grows back, exactly as LIBSVM's `Cache::get_data`; `swap_index` permutes every cached
//! column, dropping a column that covers only one of the two positions. Shrinking permutes the
//! variables as LIBSVM does, so the active set is a contiguous prefix and the inner loops run over
//! contiguous memory.
//!
//! The kernel values come from a [`KernelSource`]: training rows with their squared norms (the
//! LIBSVM formula exp(−γ(‖x‖² + ‖y‖² − 2x·y))), or a precomputed squared-distance matrix, which the
//! GA uses so that every γ only exponentiates.

/// LIBSVM's `TAU`, the floor of a non-positive quadratic coefficient.
const TAU: f64 = 1e-12;

/// Supplies kernel values K(a, b) between samples named by source indices.
pub(crate) trait KernelSource: Sync {
    /// Writes K(a, b) for every `b` in `bs` into `out` (same length), rounded to `f32`.
    fn fill(&self, a: usize, bs: &[usize], out: &mut [f32]);
    /// K(a, a) in full precision (LIBSVM's `QD`).
    fn diag(&self, a: usize) -> f64;
}

/// RBF kernel over row-major training rows, LIBSVM's `kernel_rbf` formula.
pub(crate) struct RowKernel<'a> {
    flat: &'a [f64],
    d: usize,
    sq: Vec<f64>,
    gamma: f64,
}

impl<'a> RowKernel<'a> {
    /// `flat` holds the rows one after another, each of `d` values.
    pub(crate) fn new(flat: &'a [f64], d: usize, gamma: f64) -> Self {
        let sq = flat
            .chunks_exact(d)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect();
        RowKernel { flat, d, sq, gamma }
    }

    fn value(&self, a: usize, b: usize) -> f64 {
        let ra = &self.flat[a * self.d..(a + 1) * self.d];
        let rb = &self.flat[b * self.d..(b + 1) * self.d];
        let dot: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
        (-self.gamma * (self.sq[a] + self.sq[b] - 2.0 * dot)).exp()
    }
}

impl KernelSource for RowKernel<'_> {
    fn fill(&self, a: usize, bs: &[usize], out: &mut [f32]) {
        for (o, &b) in out.iter_mut().zip(bs) {
            *o = self.value(a, b) as f32;
        }
    }

    fn diag(&self, a: usize) -> f64 {
        self.value(a, a)
    }
}

/// RBF kernel over a precomputed `m × m` matrix of squared distances (row-major, `f32`).
pub(crate) struct DistKernel<'a> {
    /// Squared distances, `d2[a * m + b]`.
    pub d2: &'a [f32],
    /// Side of the matrix.
    pub m: usize,
    /// RBF width γ.
    pub gamma: f32,
}

impl KernelSource for DistKernel<'_> {
    fn fill(&self, a: usize, bs: &[usize], out: &mut [f32]) {
        let row = &self.d2[a * self.m..(a + 1) * self.m];
        let g = -self.gamma;
        for (o, &b) in out.iter_mut().zip(bs) {
            *o = (g * row[b]).exp();
        }
    }

    fn diag(&self, _a: usize) -> f64 {
        1.0
    }
}

/// One binary C-SVC problem: samples (by source index), sides and box bounds.
pub(crate) struct BinaryProblem<'a> {
    /// Kernel values between source indices.
    pub kernel: &'a dyn KernelSource,
    /// Source index of each sample of the problem.
    pub idx: &'a [usize],
    /// `true` for the positive side (y = +1).
    pub positive: &'a [bool],
    /// Box bound of the positive samples (LIBSVM `Cp` = C·w_i).
    pub c_pos: f64,
    /// Box bound of the negative samples (`Cn`).
    pub c_neg: f64,
    /// Stopping tolerance ε.
    pub eps: f64,
    /// LIBSVM's shrinking heuristic (`-h 1`).
    pub shrinking: bool,
    /// Kernel cache size in bytes (LIBSVM `-m`, 100 MB by default); at least two columns are kept.
    pub cache_bytes: usize,
}

/// The solution of a binary problem in the problem's sample order.
#[derive(Debug, Clone)]
pub(crate) struct BinarySolution {
    /// y_i α_i of every sample (0 for non-support vectors).
    pub coef: Vec<f64>,
    /// The bias ρ; f(x) = Σ coef_i K(x_i, x) − ρ.
    pub rho: f64,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Status {
    Lower,
    Upper,
    Free,
}

/// LRU cache of Q columns in the solver's (permuted) positions.
struct QCache<'a> {
    kernel: &'a dyn KernelSource,
    src: Vec<usize>,
    y: Vec<i8>,
    cols: Vec<Vec<f32>>,
    stamp: Vec<u64>,
    clock: u64,
    used: usize,
    budget: usize,
}

impl QCache<'_> {
    /// Makes column `i` valid over `0..len`, evicting least-recently-used columns other than `i`
    /// and `keep` when the budget is exceeded.
    fn ensure(&mut self, i: usize, len: usize, keep: usize) {
        self.clock += 1;
        self.stamp[i] = self.clock;
        let have = self.cols[i].len();
        if have >= len {
            return;
        }
        let need = len - have;
        while self.used + need > self.budget {
            let victim = (0..self.cols.len())
                .filter(|&t| t != i && t != keep && !self.cols[t].is_empty())
                .min_by_key(|&t| self.stamp[t]);
            let Some(v) = victim else { break };
            self.used -= self.cols[v].len();
            self.cols[v] = Vec::new();
        }
        let col = &mut self.cols[i];
        col.resize(len, 0.0);
        self.kernel
            .fill(self.src[i], &self.src[have..len], &mut col[have..len]);
        let yi = self.y[i];
        for (q, &yt) in col[have..len].iter_mut().zip(&self.y[have..len]) {
            if yt != yi {
                *q = -*q;
            }
        }
        self.used += need;
    }

    /// LIBSVM `Cache::swap_index` + `SVC_Q::swap_index` (the caller swaps its own arrays).
    fn swap(&mut self, i: usize, j: usize) {
        if i == j {
            return;
        }
        self.cols.swap(i, j);
        self.stamp.swap(i, j);
        self.src.swap(i, j);
        self.y.swap(i, j);
        let (lo, hi) = if i < j { (i, j) } else { (j, i) };
        for col in &mut self.cols {
            if col.len() > lo {
                if col.len() > hi {
                    col.swap(lo, hi);
                } else {
                    self.used -= col.len();
                    *col = Vec::new();
                }
            }
        }
    }
}

/// The SMO state, in permuted positions.
struct Solver<'a> {
    q: QCache<'a>,
    qd: Vec<f64>,
    alpha: Vec<f64>,
    status: Vec<Status>,
    g: Vec<f64>,
    g_bar: Vec<f64>,
    c: Vec<f64>,
    active_set: Vec<usize>,
    active_size: usize,
    l: usize,
    eps: f64,
    unshrink: bool,
}

impl Solver<'_> {
    fn y(&self, t: usize) -> i8 {
        self.q.y[t]
    }

    fn update_status(&mut self, t: usize) {
        self.status[t] = if self.alpha[t] >= self.c[t] {
            Status::Upper
        } else if self.alpha[t] <= 0.0 {
            Status::Lower
        } else {
            Status::Free
        };
    }

    fn is_upper(&self, t: usize) -> bool {
        self.status[t] == Status::Upper
    }

    fn is_lower(&self, t: usize) -> bool {
        self.status[t] == Status::Lower
    }

    fn swap_index(&mut self, i: usize, j: usize) {
        self.q.swap(i, j);
        self.qd.swap(i, j);
        self.alpha.swap(i, j);
        self.status.swap(i, j);
        self.g.swap(i, j);
        self.g_bar.swap(i, j);
        self.c.swap(i, j);
        self.active_set.swap(i, j);
    }

    /// LIBSVM `select_working_set`; `None` when optimal within ε.
    fn select_working_set(&mut self) -> Option<(usize, usize)> {
        let mut gmax = f64::NEG_INFINITY;
        let mut gmax2 = f64::NEG_INFINITY;
        let mut gmax_idx = None;
        for t in 0..self.active_size {
            if self.y(t) == 1 {
                if !self.is_upper(t) && -self.g[t] >= gmax {
                    gmax = -self.g[t];
                    gmax_idx = Some(t);
                }
            } else if !self.is_lower(t) && self.g[t] >= gmax {
                gmax = self.g[t];
                gmax_idx = Some(t);
            }
        }
        let i = gmax_idx?;
        let n = self.active_size;
        self.q.ensure(i, n, usize::MAX);
        let qi = &self.q.cols[i];
        let yi = f64::from(self.q.y[i]);
        let qdi = self.qd[i];
        let mut gmin_idx = None;
        let mut obj_diff_min = f64::INFINITY;
        for j in 0..n {
            let gj = self.g[j];
            if self.q.y[j] == 1 {
                if self.status[j] != Status::Lower {
                    let grad_diff = gmax + gj;
                    if gj >= gmax2 {
                        gmax2 = gj;
                    }
                    if grad_diff > 0.0 {
                        let quad = qdi + self.qd[j] - 2.0 * yi * f64::from(qi[j]);
                        let obj = -(grad_diff * grad_diff) / if quad > 0.0 { quad } else { TAU };
                        if obj <= obj_diff_min {
                            gmin_idx = Some(j);
                            obj_diff_min = obj;
                        }
                    }
                }
            } else if self.status[j] != Status::Upper {
                let grad_diff = gmax - gj;
                if -gj >= gmax2 {
                    gmax2 = -gj;
                }
                if grad_diff > 0.0 {
                    let quad = qdi + self.qd[j] + 2.0 * yi * f64::from(qi[j]);
                    let obj = -(grad_diff * grad_diff) / if quad > 0.0 { quad } else { TAU };
                    if obj <= obj_diff_min {
                        gmin_idx = Some(j);
                        obj_diff_min = obj;
                    }
                }
            }
        }
        if gmax + gmax2 < self.eps {
            return None;
        }
        gmin_idx.map(|j| (i, j))
    }

    fn be_shrunk(&self, t: usize, gmax1: f64, gmax2: f64) -> bool {
        if self.is_upper(t) {
            if self.y(t) == 1 {
                -self.g[t] > gmax1
            } else {
                -self.g[t] > gmax2
            }
        } else if self.is_lower(t) {
            if self.y(t) == 1 {
                self.g[t] > gmax2
            } else {
                self.g[t] > gmax1
            }
        } else {
            false
        }
    }

    fn do_shrinking(&mut self) {
        let mut gmax1 = f64::NEG_INFINITY;
        let mut gmax2 = f64::NEG_INFINITY;
        for t in 0..self.active_size {
            let g = self.g[t];
            if self.y(t) == 1 {
                if !self.is_upper(t) && -g >= gmax1 {
                    gmax1 = -g;
                }
                if !self.is_lower(t) && g >= gmax2 {
                    gmax2 = g;
                }
            } else {
                if !self.is_upper(t) && -g >= gmax2 {
                    gmax2 = -g;
                }
                if !self.is_lower(t) && g >= gmax1 {
                    gmax1 = g;
                }
            }
        }
        if !self.unshrink && gmax1 + gmax2 <= self.eps * 10.0 {
            self.unshrink = true;
            self.reconstruct_gradient();
            self.active_size = self.l;
        }
        let mut t = 0;
        while t < self.active_size {
            if self.be_shrunk(t, gmax1, gmax2) {
                self.active_size -= 1;
                while self.active_size > t {
                    if !self.be_shrunk(self.active_size, gmax1, gmax2) {
                        self.swap_index(t, self.active_size);
                        break;
                    }
                    self.active_size -= 1;
                }
            }
            t += 1;
        }
    }

    fn reconstruct_gradient(&mut self) {
        let (n, l) = (self.active_size, self.l);
        if n == l {
            return;
        }
        for j in n..l {
            self.g[j] = self.g_bar[j] - 1.0;
        }
        let nr_free = (0..n).filter(|&j| self.status[j] == Status::Free).count();
        if nr_free * l > 2 * n * (l - n) {
            for i in n..l {
                self.q.ensure(i, n, usize::MAX);
                let qi = &self.q.cols[i];
                let mut s = 0.0;
                for j in 0..n {
                    if self.status[j] == Status::Free {
                        s += self.alpha[j] * f64::from(qi[j]);
                    }
                }
                self.g[i] += s;
            }
        } else {
            for i in 0..n {
                if self.status[i] == Status::Free {
                    self.q.ensure(i, l, usize::MAX);
                    let qi = &self.q.cols[i];
                    let ai = self.alpha[i];
                    for j in n..l {
                        self.g[j] += ai * f64::from(qi[j]);
                    }
                }
            }
        }
    }

    fn calculate_rho(&self) -> f64 {
        let mut nr_free = 0usize;
        let (mut ub, mut lb, mut sum_free) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for t in 0..self.active_size {
            let yg = f64::from(self.y(t)) * self.g[t];
            match self.status[t] {
                Status::Upper => {
                    if self.y(t) == -1 {
                        ub = ub.min(yg);
                    } else {
                        lb = lb.max(yg);
                    }
                }
                Status::Lower => {
                    if self.y(t) == 1 {
                        ub = ub.min(yg);
                    } else {
                        lb = lb.max(yg);
                    }
                }
                Status::Free => {
                    nr_free += 1;
                    sum_free += yg;
                }
            }
        }
        if nr_free > 0 {
            sum_free / nr_free as f64
        } else {
            (ub + lb) / 2.0
        }
    }

    /// LIBSVM's two-variable update of (i, j) and the gradient updates that follow it.
    fn take_step(&mut self, i: usize, j: usize) {
        let n = self.active_size;
        self.q.ensure(i, n, usize::MAX);
        self.q.ensure(j, n, i);
        let (ci, cj) = (self.c[i], self.c[j]);
        let (old_i, old_j) = (self.alpha[i], self.alpha[j]);
        let qij = f64::from(self.q.cols[i][j]);
        let (mut ai, mut aj) = (old_i, old_j);
        if self.y(i) != self.y(j) {
            let mut quad = self.qd[i] + self.qd[j] + 2.0 * qij;
            if quad <= 0.0 {
                quad = TAU;
            }
            let delta = (-self.g[i] - self.g[j]) / quad;
            let diff = ai - aj;
            ai += delta;
            aj += delta;
            if diff > 0.0 {
                if aj < 0.0 {
                    aj = 0.0;
                    ai = diff;
                }
            } else if ai < 0.0 {
                ai = 0.0;
                aj = -diff;
            }
            if diff > ci - cj {
                if ai > ci {
                    ai = ci;
                    aj = ci - diff;
                }
            } else if aj > cj {
                aj = cj;
                ai = cj + diff;
            }
        } else {
            let mut quad = self.qd[i] + self.qd[j] - 2.0 * qij;
            if quad <= 0.0 {
                quad = TAU;
            }
            let delta = (self.g[i] - self.g[j]) / quad;
            let sum = ai + aj;
            ai -= delta;
            aj += delta;
            if sum > ci {
                if ai > ci {
                    ai = ci;
                    aj = sum - ci;
                }
            } else if aj < 0.0 {
                aj = 0.0;
                ai = sum;
            }
            if sum > cj {
                if aj > cj {
                    aj = cj;
                    ai = sum - cj;
                }
            } else if ai < 0.0 {
                ai = 0.0;
                aj = sum;
            }
        }
        self.alpha[i] = ai;
        self.alpha[j] = aj;
        let (dai, daj) = (ai - old_i, aj - old_j);
        {
            let qi = &self.q.cols[i][..n];
            let qj = &self.q.cols[j][..n];
            for ((g, &a), &b) in self.g[..n].iter_mut().zip(qi).zip(qj) {
                *g += f64::from(a) * dai + f64::from(b) * daj;
            }
        }
        let ui = self.is_upper(i);
        let uj = self.is_upper(j);
        self.update_status(i);
        self.update_status(j);
        let l = self.l;
        for (t, was_upper, ct) in [(i, ui, ci), (j, uj, cj)] {
            if was_upper != self.is_upper(t) {
                self.q.ensure(t, l, usize::MAX);
                let sign = if was_upper { -ct } else { ct };
                for (gb, &q) in self.g_bar.iter_mut().zip(&self.q.cols[t][..l]) {
                    *gb += sign * f64::from(q);
                }
            }
        }
    }
}

/// Solves one binary C-SVC dual from α = 0 as LIBSVM's `solve_c_svc` does.
pub(crate) fn solve(p: &BinaryProblem) -> BinarySolution {
    let l = p.idx.len();
    let y: Vec<i8> = p.positive.iter().map(|&b| if b { 1 } else { -1 }).collect();
    let budget = (p.cache_bytes / 4).max(2 * l);
    let mut s = Solver {
        qd: p.idx.iter().map(|&a| p.kernel.diag(a)).collect(),
        c: y.iter()
            .map(|&v| if v > 0 { p.c_pos } else { p.c_neg })
            .collect(),
        q: QCache {
            kernel: p.kernel,
            src: p.idx.to_vec(),
            y,
            cols: vec![Vec::new(); l],
            stamp: vec![0; l],
            clock: 0,
            used: 0,
            budget,
        },
        alpha: vec![0.0; l],
        status: vec![Status::Lower; l],
        g: vec![-1.0; l],
        g_bar: vec![0.0; l],
        active_set: (0..l).collect(),
        active_size: l,
        l,
        eps: p.eps,
        unshrink: false,
    };
    let max_iter = 10_000_000usize.max(l.saturating_mul(100));
    let mut counter = l.min(1000) + 1;
    let mut iter = 0;
    while iter < max_iter {
        counter -= 1;
        if counter == 0 {
            counter = l.min(1000);
            if p.shrinking {
                s.do_shrinking();
            }
        }
        let (i, j) = match s.select_working_set() {
            Some(ij) => ij,
            None => {
                s.reconstruct_gradient();
                s.active_size = l;
                match s.select_working_set() {
                    Some(ij) => {
                        counter = 1;
                        ij
                    }
                    None => break,
                }
            }
        };
        iter += 1;
        s.take_step(i, j);
    }
    if iter >= max_iter && s.active_size < l {
        s.reconstruct_gradient();
        s.active_size = l;
    }
    let rho = s.calculate_rho();
    let mut coef = vec![0.0; l];
    for t in 0..l {
        coef[s.active_set[t]] = f64::from(s.q.y[t]) * s.alpha[t];
    }
    BinarySolution { coef, rho }
}
