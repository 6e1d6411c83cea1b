//! The spring's static solve on the rig: the bounded Newton iteration over the force-driven
//! axes and the shackle swings, its predictor (a secant Jacobian with a learnt curvature), the
//! chord steps on the remembered Jacobian and the continuation that bounds the worst case.
//! Fixed-size arithmetic on the stack: no allocation, no panic, a bounded iteration count.

use nalgebra::{SMatrix, Vector6};

use crate::AxisMode;
use crate::half::{HalfForce, NE};
use crate::linalg::Inverse;

use super::kinematics::J56;
use super::{AX_Z, EndKind, LeafSpring, SpringState};

pub(super) const MAX_OUTER: u32 = 25;
/// Outer iterations that may use the remembered Jacobian before Newton proper.
const CHORD_STEPS: u32 = 2;
const MAX_SUBSTEPS: u32 = 16;
/// Secant updates the remembered inverse follows by Sherman–Morrison before it is inverted
/// afresh from the Jacobian (about once a second at 1 kHz).
const RESYNC_UPDATES: u32 = 1024;
/// The largest residual [N, N·m] the predictor's curvature term may take off or learn from,
/// whatever the move: ten times the force tolerance, what a small smooth 1 kHz move leaves (a
/// few tenths of a newton).
const CURVATURE_MAX: f64 = 10.0 * FORCE_TOL;
/// And beyond it, the share of the largest residual change a prediction cancels: a fast
/// smooth move (±30 mm at 2 Hz) misses by a few newtons, a few per cent of what it changes.
/// One bound for every row: a shackle's balance hardly changes to first order, so its own
/// change says nothing about how large its curvature may be.
const CURVATURE_SHARE: f64 = 0.1;

/// The smallest squared move [m², rad²] the predictor learns from, its secant and its
/// curvature (1 µm or 1 µrad): below, a change of force over it is the solve's tolerance
/// and round-off, not the spring.
const LEARN_MIN_MOVE: f64 = 1e-12;
/// Residual tolerance for forces [N] and moments [N·m]: 4 ppm of a 50 kN design load, a
/// fiftieth of the 5 N resolution the DBC carries and far below any rig load cell. Newton
/// converges quadratically, so a tighter bound would buy one more evaluation per step for
/// digits nobody can measure.
const FORCE_TOL: f64 = 0.2;

/// What a prediction learns from: its q = d·(d + p) (see [`LeafSpring::predict`]) and the
/// largest curvature term or first residual [N, N·m] it may take off or learn from.
#[derive(Debug, Clone, Copy)]
struct Predicted {
    q: f64,
    bound: f64,
    /// Whether the curvature term was taken off (else the first residual is all of the miss).
    curved: bool,
}

/// One evaluation of the rig at a pose: what the Newton iteration tests and corrects.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    /// Each half's pin force.
    sols: [HalfForce; 2],
    /// Rig forces \[N, N·m\], friction and damper included.
    f_r: Vector6<f64>,
    /// The elastic vertical force \[N\].
    fz_el: f64,
    /// The damper's vertical force \[N\].
    fd: f64,
    /// What friction and damper add to the vertical stiffness \[N/m\].
    kz_extra: f64,
    /// Residuals of the force-driven axes and the shackle balances \[N, N·m\].
    res: [f64; 8],
    /// Each shackle's pendulum stiffness \[N/m\].
    kap: [f64; 2],
}

/// A rig Jacobian over the eight possible unknowns (six axes, two shackle swings), the
/// inverse of its block over the unknowns it was solved for, those unknowns, and the targets'
/// modes then.
#[derive(Debug, Clone, Copy)]
pub(super) struct JacobianMemo {
    jm: [[f64; 8]; 8],
    inv: Inverse<8>,
    active: [usize; 8],
    n: usize,
    modes: [AxisMode; 6],
    /// Per row: what a linear prediction misses per unit squared move (the curvature the
    /// Jacobian cannot carry), learnt from each prediction's first residual.
    curv: [f64; 8],
    /// Secant updates since the inverse was last taken from `jm` itself.
    updates: u32,
    /// The move [m, rad] along which `jm` was last made a secant (zero for a tangent).
    last_move: [f64; 8],
}

impl JacobianMemo {
    /// Adds a solved correction `x` (in `active` order) to the axes and swings.
    fn apply(&self, x: &[f64; 8], r: &mut Vector6<f64>, s: &mut [f64; 2]) {
        for (p, &ip) in self.active[..self.n].iter().enumerate() {
            if ip < 6 {
                r[ip] += x[p];
            } else {
                s[ip - 6] += x[p];
            }
        }
    }
}

impl LeafSpring {
    /// Solves the rig for `(mode, target)` per axis (SI) and commits friction/damper state if
    /// `commit`. Returns `None` if the solve did not converge (state untouched).
    ///
    /// Newton from the last state first; if that fails (a large jump: a cold start, a rig
    /// step), the same targets are approached from the last committed state in 2, 4, … 16
    /// increments (continuation), so the worst case stays bounded.
    pub fn solve(&mut self, targets: &[(AxisMode, f64); 6], commit: bool) -> Option<SpringState> {
        self.solve_then(targets, commit, |st| *st)
    }

    /// [`Self::solve`], handing the state to `then` where it lies: the state is a third of a
    /// kilobyte, and the step's copy of it out of an `Option` cost a tenth of its bookkeeping.
    pub(super) fn solve_then<T>(
        &mut self,
        targets: &[(AxisMode, f64); 6],
        commit: bool,
        then: impl FnOnce(&SpringState) -> T,
    ) -> Option<T> {
        let (r0, s0, moved) = self.predict(targets);
        let mut found = self.newton(targets, r0, s0);
        let predicted = moved.filter(|_| found.is_some());
        if found.is_none() && self.memo.is_some() {
            // A prediction that led astray (a contact closing, a mode change): from the last
            // state, as without one.
            self.memo = None;
            found = self.newton(targets, self.warm_pose, self.warm_swing);
        }
        let mut n = 2;
        if found.is_none() {
            self.continuations += 1;
        }
        while found.is_none() && n <= MAX_SUBSTEPS {
            found = self.continuation(targets, n);
            n *= 2;
        }
        let st = found.as_ref()?;
        if commit {
            if let Some(pred) = &predicted {
                self.learn_curvature(targets, pred);
            }
            self.secant_update(targets, st);
            self.warm_pose = st.rig_pose;
            self.warm_swing = st.eye_swing;
            self.last_force = st.f_rig;
            self.shackle_residual = st.shackle_residual;
            let z = st.rig_pose[AX_Z];
            if let Some(fr) = &mut self.friction {
                fr.commit(z, st.friction);
            }
            if let Some(d) = &mut self.damper {
                d.commit(z);
            }
        }
        Some(then(st))
    }

    /// Broyden's update of the remembered Jacobian along the step from the committed state
    /// to `st`: the rows of the free unknowns then give exactly the change of force the step
    /// made. Without it the Jacobian is the one of the last Newton proper, and the prediction
    /// drifts as the rig moves away from where it was taken — by a newton a step for the
    /// shipped spring's shackle under a vertical ripple, five times the force tolerance — so
    /// every step paid a chord correction and a second evaluation.
    fn secant_update(&mut self, targets: &[(AxisMode, f64); 6], st: &SpringState) {
        let Some(m) = self.memo.as_mut() else {
            return;
        };
        if m.modes != targets.map(|t| t.0) {
            return;
        }
        let mut dx = [0.0; 8];
        for (k, d) in dx.iter_mut().take(6).enumerate() {
            *d = st.rig_pose[k] - self.warm_pose[k];
        }
        for i in 0..2 {
            dx[6 + i] = st.eye_swing[i] - self.warm_swing[i];
        }
        let nn: f64 = dx.iter().map(|v| v * v).sum();
        // A move below a micrometre (or microradian) changes the forces by less than the
        // solve's own tolerance band: the secant of such a step is that noise over a tiny
        // move, and it would wreck the Jacobian (a held input at 10 kHz is nine such steps
        // in ten, and one of them once predicted a brake axis 360 mm away).
        if !(nn >= LEARN_MIN_MOVE && nn.is_finite()) {
            return;
        }
        // Each free row changes by c_p dxᵀ: over the solved block a rank-one change
        // c vᵀ (v the unknowns' part of dx), which the inverse follows.
        let (mut c, mut v) = ([0.0; 8], [0.0; 8]);
        let per_nn = 1.0 / nn;
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            let df = if ip < 6 {
                st.f_rig[ip] - self.last_force[ip]
            } else {
                st.shackle_residual[ip - 6] - self.shackle_residual[ip - 6]
            };
            let row = &mut m.jm[ip];
            let pred: f64 = row.iter().zip(&dx).map(|(j, d)| j * d).sum();
            c[p] = (df - pred) * per_nn;
            for (j, d) in row.iter_mut().zip(&dx) {
                *j += c[p] * d;
            }
            v[p] = dx[ip];
        }
        m.updates += 1;
        m.last_move = dx;
        let ok = if m.updates >= RESYNC_UPDATES {
            // Each update rounds: an hour at 1 kHz would pile 3.6 million of them onto the
            // inverse. Now and then it is taken from the Jacobian it follows instead.
            m.updates = 0;
            let (jm, active) = (&m.jm, &m.active);
            Inverse::new(m.n, |p, q| jm[active[p]][active[q]])
                .map(|inv| m.inv = inv)
                .is_some()
        } else {
            m.inv.rank_one_update(&c, &v)
        };
        if !ok {
            // An update that made it singular: Newton proper refreshes it next time.
            self.memo = None;
        }
    }

    /// The start of the next Newton solve: the last state moved along the last Jacobian so
    /// that, to first order, the force-driven axes meet their new targets and the shackles
    /// stay balanced after the displacement-driven axes moved. A rig ripple of a fraction of
    /// a millimetre a cycle is then met within the force tolerance by the first evaluation,
    /// which needs neither the halves' tangents nor a second evaluation. Without a memo (the
    /// first step, after a reset, a mode change) the last state itself.
    ///
    /// A linear prediction misses the curvature. With the Jacobian a secant along the last
    /// move p, a quadratic residual misses by ½ H(d, d + p) for the move d (not ½ H(d, d): the
    /// secant's slope is the one halfway along p), which the memo's `curv` carries per row
    /// as a multiple of q = d·(d + p): learnt at constant speed, it then predicts a turn
    /// (d = −p, no miss) as well. That is taken off too. Returns what the curvature learns
    /// from once the step is solved (`None`: no prediction).
    fn predict(
        &self,
        targets: &[(AxisMode, f64); 6],
    ) -> (Vector6<f64>, [f64; 2], Option<Predicted>) {
        let (mut r, mut s) = (self.warm_pose, self.warm_swing);
        let Some(m) = &self.memo else {
            return (r, s, None);
        };
        if targets.iter().zip(&m.modes).any(|((a, _), b)| a != b) {
            return (r, s, None);
        }
        // How far each displacement-driven axis moves (zero for the others), so that every
        // loop below runs over all six without a branch.
        let dr: [f64; 6] = std::array::from_fn(|k| match targets[k] {
            (AxisMode::Displacement, v) => v - self.warm_pose[k],
            (AxisMode::Force, _) => 0.0,
        });
        let mut b = [0.0; 8];
        let mut scale = 0.0f64;
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            // Residual change to cancel: the new target less the last force (force rows; a
            // shackle's balance target is zero), less what the moved displacement axes add.
            let mut rhs = if ip < 6 {
                targets[ip].1 - self.last_force[ip]
            } else {
                -self.shackle_residual[ip - 6]
            };
            for (j, d) in m.jm[ip][..6].iter().zip(&dr) {
                rhs -= j * d;
            }
            b[p] = rhs;
            scale = scale.max(rhs.abs());
        }
        if !m.inv.solve(&mut b) {
            return (r, s, None);
        }
        let mut d = [0.0; 8];
        d[..6].copy_from_slice(&dr);
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            d[ip] = b[p];
        }
        let q: f64 = d.iter().zip(&m.last_move).map(|(a, p)| a * (a + p)).sum();
        let bound = CURVATURE_MAX.max(CURVATURE_SHARE * scale);
        let mut c = [0.0; 8];
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            c[p] = -m.curv[ip] * q;
        }
        // Only the small remainder of a smooth move: anything larger is not curvature.
        let small = c.iter().all(|v| v.abs() <= bound);
        let curved = small && m.inv.solve(&mut c);
        if curved {
            for (bp, cp) in b[..m.n].iter_mut().zip(&c) {
                *bp += cp;
            }
        }
        m.apply(&b, &mut r, &mut s);
        (r, s, Some(Predicted { q, bound, curved }))
    }

    /// Adds what the last prediction missed (its first residual, per unit of its `q`) to the
    /// memo's curvature.
    fn learn_curvature(&mut self, targets: &[(AxisMode, f64); 6], pred: &Predicted) {
        let Some(m) = self.memo.as_mut() else {
            return;
        };
        let q = pred.q;
        if m.modes != targets.map(|t| t.0) || !(q.is_finite() && q.abs() >= LEARN_MIN_MOVE) {
            return;
        }
        // A first residual past the bound is a contact closing, friction turning, a jump in
        // the input: nothing a smooth move's curvature predicts. Keep what the smooth move
        // before it taught, rather than learn from it: the motion after a jump in the rig's
        // command is most often the smooth one again.
        let regular = m.active[..m.n]
            .iter()
            .all(|&ip| self.first_res[ip].abs() <= pred.bound);
        if !regular {
            return;
        }
        // What the prediction took off, plus what it still missed. A curvature too large to
        // take off is replaced by what this move shows.
        let per_q = 1.0 / q;
        for &ip in &m.active[..m.n] {
            let took = if pred.curved { m.curv[ip] } else { 0.0 };
            let c = took + self.first_res[ip] * per_q;
            m.curv[ip] = if c.is_finite() { c } else { 0.0 };
        }
    }

    fn continuation(&mut self, targets: &[(AxisMode, f64); 6], n: u32) -> Option<SpringState> {
        let (mut r, mut s) = (self.warm_pose, self.warm_swing);
        let mut last = None;
        for k in 1..=n {
            let w = k as f64 / n as f64;
            let mut t = *targets;
            for (j, (m, v)) in t.iter_mut().enumerate() {
                let from = match m {
                    AxisMode::Displacement => self.warm_pose[j],
                    AxisMode::Force => self.last_force[j],
                };
                *v = from + w * (*v - from);
            }
            let st = self.newton(&t, r, s)?;
            r = st.rig_pose;
            s = st.eye_swing;
            last = Some(st);
        }
        last
    }

    fn newton(
        &mut self,
        targets: &[(AxisMode, f64); 6],
        mut r: Vector6<f64>,
        mut s: [f64; 2],
    ) -> Option<SpringState> {
        let (active, n) = self.unknowns(targets, &mut r, &mut s);
        for it in 1..=MAX_OUTER {
            let ev = self.evaluate(targets, &r, &s)?;
            if it == 1 {
                self.first_res = ev.res;
            }
            if active[..n].iter().all(|&k| ev.res[k].abs() < FORCE_TOL) {
                let mut st = self.state(r, s, &ev, it);
                st.shackle_residual = [ev.res[6], ev.res[7]];
                return Some(st);
            }
            // The first corrections use the remembered Jacobian (a chord step: no tangents of
            // the halves, which cost as much as an evaluation); if they do not converge, Newton
            // proper takes over and refreshes the memo.
            if it <= CHORD_STEPS && self.chord_step(targets, &ev.res, &mut r, &mut s) {
                continue;
            }
            self.newton_step(targets, &ev, (active, n), &mut r, &mut s)?;
        }
        None
    }

    /// The Newton system's unknowns, `(indices, count)`: the force-driven axes and the shackle
    /// swings. Displacement-driven axes are set in `r` outright and fixed eyes' swings in `s`
    /// to zero, so the system is only as large as the rig leaves free.
    fn unknowns(
        &self,
        targets: &[(AxisMode, f64); 6],
        r: &mut Vector6<f64>,
        s: &mut [f64; 2],
    ) -> ([usize; 8], usize) {
        let mut active = [0usize; 8];
        let mut n = 0;
        for (k, (m, v)) in targets.iter().enumerate() {
            match m {
                AxisMode::Displacement => r[k] = *v,
                AxisMode::Force => {
                    active[n] = k;
                    n += 1;
                }
            }
        }
        for (i, end) in self.ends.iter().enumerate() {
            match end {
                EndKind::Shackle { .. } => {
                    active[n] = 6 + i;
                    n += 1;
                }
                EndKind::Fixed => s[i] = 0.0,
            }
        }
        (active, n)
    }

    /// The halves' forces at rig pose `r` and swings `s`, the rig forces with friction and
    /// damper, and the residuals against `targets`; `None` if a half's solve fails. Forces
    /// only: the tangents are needed only if another Newton step follows.
    fn evaluate(
        &mut self,
        targets: &[(AxisMode, f64); 6],
        r: &Vector6<f64>,
        s: &[f64; 2],
    ) -> Option<Evaluation> {
        let mut sols = [HalfForce::default(); 2];
        let mut f_ra = [0.0; 6];
        let ra: [f64; 6] = (*r).into();
        for i in 0..2 {
            let jt = &self.jac_t[i];
            let mut e = jt.mul(&ra);
            e[0] += s[i];
            let sol = self.halves[i].solve_force(&e.into());
            if !sol.converged {
                return None;
            }
            let mut f: [f64; NE] = sol.force.into();
            f[2] += self.preload[i];
            jt.tr_mul_add(&f, &mut f_ra);
            sols[i] = sol;
        }
        let mut f_r = Vector6::from(f_ra);
        let fz_el = f_r[AX_Z];
        let z = r[AX_Z];
        // Friction and damper on the vertical axis; their slopes are kept for the Jacobian.
        let (mut fz, mut kz_extra) = (fz_el, 0.0);
        if let Some(fr) = &self.friction {
            let ev = fr.eval(z, fz_el, 0.0);
            fz = ev.force;
            kz_extra = ev.slope;
        }
        let mut fd = 0.0;
        if let Some(d) = &self.damper {
            let (f, k) = d.eval(z);
            fd = f;
            fz += f;
            kz_extra += k;
        }
        f_r[AX_Z] = fz;

        let mut res = [0.0; 8];
        for (k, (m, v)) in targets.iter().enumerate() {
            if *m == AxisMode::Force {
                res[k] = f_r[k] - v;
            }
        }
        let mut kap = [0.0; 2];
        for i in 0..2 {
            let EndKind::Shackle { length, hanging } = self.ends[i] else {
                continue;
            };
            let sg = if hanging { 1.0 } else { -1.0 };
            kap[i] = sg * (sols[i].force[2] + self.preload[i]) / length;
            res[6 + i] = sols[i].force[0] + kap[i] * s[i];
        }
        Some(Evaluation {
            sols,
            f_r,
            fz_el,
            fd,
            kz_extra,
            res,
            kap,
        })
    }

    /// A chord step: the correction for residuals `res` from the remembered Jacobian, applied
    /// to `r` and `s` if the memo fits the targets' modes and solves (else `false`, untouched).
    fn chord_step(
        &self,
        targets: &[(AxisMode, f64); 6],
        res: &[f64; 8],
        r: &mut Vector6<f64>,
        s: &mut [f64; 2],
    ) -> bool {
        let Some(m) = self
            .memo
            .as_ref()
            .filter(|m| m.modes == targets.map(|t| t.0))
        else {
            return false;
        };
        let mut b = [0.0; 8];
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            b[p] = -res[ip];
        }
        if m.inv.solve(&mut b) {
            m.apply(&b, r, s);
            true
        } else {
            false
        }
    }

    /// A Newton step proper over the unknowns `(active, n)`: the rig Jacobian at `ev`, its
    /// inverse remembered for the next step's predictor, the correction applied to `r` and
    /// `s`. `None` if the Jacobian is singular.
    fn newton_step(
        &mut self,
        targets: &[(AxisMode, f64); 6],
        ev: &Evaluation,
        (active, n): ([usize; 8], usize),
        r: &mut Vector6<f64>,
        s: &mut [f64; 2],
    ) -> Option<()> {
        let jm = self.rig_jacobian(s, &ev.kap, ev.kz_extra);
        let mut b = [0.0; 8];
        for (p, &ip) in active[..n].iter().enumerate() {
            b[p] = -ev.res[ip];
        }
        let Some(inv) = Inverse::new(n, |p, q| jm[active[p]][active[q]]) else {
            self.memo = None;
            return None;
        };
        let modes = targets.map(|t| t.0);
        let curv = match &self.memo {
            Some(old) if old.modes == modes => old.curv,
            _ => [0.0; 8],
        };
        let m = JacobianMemo {
            jm,
            inv,
            active,
            n,
            modes,
            curv,
            updates: 0,
            last_move: [0.0; 8],
        };
        if !m.inv.solve(&mut b) {
            return None;
        }
        m.apply(&b, r, s);
        self.memo = Some(m);
        Some(())
    }

    /// The rig Jacobian over all eight unknowns at the halves' last solves: row k < 6 the
    /// derivative of rig force k, rows 6, 7 the shackle balances, columns the six axes and
    /// the two swings. `kap` is each shackle's pendulum stiffness, `kz_extra` what friction
    /// and damper add on the vertical axis.
    fn rig_jacobian(&self, s: &[f64; 2], kap: &[f64; 2], kz_extra: f64) -> [[f64; 8]; 8] {
        let tangents = [self.halves[0].tangent(), self.halves[1].tangent()];
        // Dense here: matrix products, at a Newton step proper only.
        let jac_t = self.jac_t.map(|m| {
            let a = m.to_dense();
            J56::from_fn(|r, c| a[r][c])
        });
        let mut k_r = SMatrix::<f64, 6, 6>::zeros();
        for (jt, t) in jac_t.iter().zip(&tangents) {
            k_r += jt.transpose() * (t * jt);
        }
        k_r[(AX_Z, AX_Z)] += kz_extra;
        let mut jm = [[0.0; 8]; 8];
        for (k, row) in jm.iter_mut().enumerate().take(6) {
            for j in 0..6 {
                row[j] = k_r[(k, j)];
            }
        }
        for i in 0..2 {
            let EndKind::Shackle { length, hanging } = self.ends[i] else {
                continue;
            };
            let row = 6 + i;
            let sg = if hanging { 1.0 } else { -1.0 };
            let g: SMatrix<f64, 1, NE> =
                tangents[i].row(0) + tangents[i].row(2) * (sg * s[i] / length);
            let gr = g * jac_t[i];
            jm[row][..6].copy_from_slice(gr.as_slice());
            jm[row][row] = g[0] + kap[i];
            // The rig rows feel the swing through the pin's x force.
            let col = jac_t[i].transpose() * tangents[i].column(0);
            for (k, r) in jm.iter_mut().enumerate().take(6) {
                r[row] = col[k];
            }
        }
        jm
    }

    /// The elastic tangent stiffness of the rig at `targets` (SI): solves without
    /// committing, then returns the Jacobian of `rig_jacobian` (friction and damper
    /// left out) and the state. `None` if the solve does not converge.
    pub fn tangent_at(
        &mut self,
        targets: &[(AxisMode, f64); 6],
    ) -> Option<([[f64; 8]; 8], SpringState)> {
        let st = self.solve(targets, false)?;
        let mut kap = [0.0; 2];
        for (i, k) in kap.iter_mut().enumerate() {
            if let EndKind::Shackle { length, hanging } = self.ends[i] {
                let sg = if hanging { 1.0 } else { -1.0 };
                *k = sg * st.eye_force[i][2] / length;
            }
        }
        Some((self.rig_jacobian(&st.eye_swing, &kap, 0.0), st))
    }
    /// The converged state at rig pose `r` and swings `s` from its evaluation `ev`, after
    /// `iterations` Newton iterations.
    fn state(&self, r: Vector6<f64>, s: [f64; 2], ev: &Evaluation, iterations: u32) -> SpringState {
        let (sols, f_r, fz_el, fd) = (&ev.sols, ev.f_r, ev.fz_el, ev.fd);
        let u = Vector6::from(self.seat_map.mul(&r.into()));
        let mut st = SpringState {
            rig_pose: r,
            seat_pose: u,
            f_rig: f_r,
            fz_elastic: fz_el,
            friction: f_r[AX_Z] - fd - fz_el,
            damper: fd,
            iterations,
            ..SpringState::default()
        };
        let mut f_seat = [0.0; 6];
        for i in 0..2 {
            let mut f: [f64; NE] = sols[i].force.into();
            f[2] += self.preload[i];
            self.jac[i].tr_mul_add(&f, &mut f_seat);
            st.eye_force[i] = self.rot[i].mul(&[f[0], f[1], f[2]]);
            st.eye_swing[i] = s[i];
            st.contact[i] = sols[i].contact_force;
            st.shortening[i] = sols[i].shortening;
        }
        st.f_seat = Vector6::from(f_seat);
        st.f_seat[2] += f_r[AX_Z] - fz_el;
        st
    }
}
