//! UMTRI leaf-friction hysteresis (seed 004, eq. 1.1), written for the fixed step, and the
//! damper table F_DAMP(dh/dt) of seed 000 eq. 5.
//!
//! Owns the envelope F_ENV = F_stiff(δ) + A(δ̇)·F_coul(δ), the approach coefficient
//! β = β_c + δ·β_s per direction of motion, the smooth sign A(δ̇) (ADAMS STEP5 scaled over
//! 1.85·V_limit so that its slope at rest is 1/V_limit) and the blend to the viscous model
//! below V_viscous. The stiffness curve is the elastic force of the beam model itself, so the
//! hysteresis sits on the physical spring. The seed's first-order delay filter for variable-step
//! integrators is not needed: the previous step's force and deflection are the state.
//! No allocation, no clock (the step size is a constructor argument).

use super::table::Table;

/// UMTRI parameters, SI units.
#[derive(Debug, Clone)]
pub struct UmtriParams {
    /// Coulomb force \[N\] against deflection \[m\] (half-width of the envelope).
    pub coulomb: Table,
    /// β_c while the deflection grows (approach to the upper envelope) \[m\].
    pub beta_c_loading: f64,
    /// β_s while the deflection grows [-].
    pub beta_s_loading: f64,
    /// β_c while the deflection shrinks \[m\].
    pub beta_c_unloading: f64,
    /// β_s while the deflection shrinks [-].
    pub beta_s_unloading: f64,
    /// Velocity that scales the smooth sign A(δ̇) [m/s]; linear damping at rest is F_coul/V_limit.
    pub v_limit: f64,
    /// Below 0.1·V_viscous the viscous model is used, above V_viscous the UMTRI model [m/s];
    /// ≤ 0 means UMTRI always.
    pub v_viscous: f64,
}

/// ADAMS STEP5 from (x0, h0) to (x1, h1), with its derivative; `inv_w` is 1 / (x1 − x0),
/// divided once where the bounds are set rather than in every step.
#[inline]
fn step5(x: f64, x0: f64, h0: f64, x1: f64, h1: f64, inv_w: f64) -> (f64, f64) {
    if x <= x0 {
        return (h0, 0.0);
    }
    if x >= x1 {
        return (h1, 0.0);
    }
    let d = (x - x0) * inv_w;
    let s = d * d * d * (10.0 - 15.0 * d + 6.0 * d * d);
    let ds = 30.0 * d * d * (1.0 - d) * (1.0 - d) * inv_w;
    (h0 + (h1 - h0) * s, (h1 - h0) * ds)
}

/// Smooth sign of the velocity: −1 … +1 over ±1.85·V_limit, its widths taken once.
#[derive(Debug, Clone, Copy)]
pub struct SmoothSign {
    /// The half-width 1.85·V_limit [m/s].
    a: f64,
    /// 1 / the full width [s/m].
    inv_w: f64,
}

impl SmoothSign {
    /// The smooth sign for `v_limit` [m/s].
    pub fn new(v_limit: f64) -> Self {
        let a = 1.85 * v_limit.max(1e-12);
        Self {
            a,
            inv_w: 1.0 / (2.0 * a),
        }
    }

    /// The sign of `v` [m/s] and its slope [s/m].
    #[inline]
    pub fn eval(&self, v: f64) -> (f64, f64) {
        step5(v, -self.a, -1.0, self.a, 1.0, self.inv_w)
    }
}

/// Friction state per spring: the previous step's friction force and deflection.
#[derive(Debug, Clone)]
pub struct Umtri {
    /// The parameters (seed 004 eq. 1.1 and its table); private, as the reciprocals below
    /// are taken from them once.
    p: UmtriParams,
    /// Multiplies the Coulomb force (a live-tuning parameter; 1 as configured). A parameter,
    /// not state: `reset` keeps it.
    pub coulomb_scale: f64,
    /// 1 / dt [1/s]: the step multiplies where it would divide.
    inv_dt: f64,
    /// A(δ̇).
    sign: SmoothSign,
    /// 1 / the viscous blend's width 0.9·V_viscous [s/m] (not finite, and unused, without
    /// a viscous model).
    inv_visc_w: f64,
    h_prev: f64,
    d_prev: f64,
    started: bool,
}

/// A friction evaluation that has not been committed yet.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrictionEval {
    /// Total force (elastic + friction) \[N\].
    pub force: f64,
    /// d force / d deflection [N/m].
    pub slope: f64,
}

impl Umtri {
    /// Friction with `p` at step `dt` \[s\], at rest.
    pub fn new(p: UmtriParams, dt: f64) -> Self {
        Self {
            inv_dt: 1.0 / dt,
            sign: SmoothSign::new(p.v_limit),
            inv_visc_w: 1.0 / (0.9 * p.v_viscous),
            p,
            coulomb_scale: 1.0,
            h_prev: 0.0,
            d_prev: 0.0,
            started: false,
        }
    }

    /// Back to rest (the scale, a parameter, is kept).
    pub fn reset(&mut self) {
        self.started = false;
        self.h_prev = 0.0;
        self.d_prev = 0.0;
    }

    /// Total force at deflection `d` given the elastic force `f_el` and its slope `k_el`.
    ///
    /// Eq. 1.1 is applied to the friction part h = F − F_stiff: h = A·F_coul + (h₋₁ − A·F_coul)·
    /// e^(−|δ−δ₋₁|/β). Where F_stiff depends on δ alone this is the seed's equation up to the
    /// elastic increment of the step; written on h, a change of elastic force at constant
    /// deflection (wind-up under braking changes the vertical load) passes through instead of
    /// being held by friction that has not slipped.
    pub fn eval(&self, d: f64, f_el: f64, k_el: f64) -> FrictionEval {
        if !self.started {
            // The first sample starts on the elastic curve: no history, no friction.
            return FrictionEval {
                force: f_el,
                slope: k_el,
            };
        }
        let p = &self.p;
        let s = d - self.d_prev;
        let v = s * self.inv_dt;
        let (a, da_dv) = self.sign.eval(v);
        let (c, dc) = p.coulomb.eval(d);
        let (c, dc) = (c * self.coulomb_scale, dc * self.coulomb_scale);
        let env = a * c;
        let denv = da_dv * self.inv_dt * c + a * dc;
        // Viscous model: the envelope itself, no memory.
        let visc = FrictionEval {
            force: env,
            slope: denv,
        };
        let (bc, bs) = if s >= 0.0 {
            (p.beta_c_loading, p.beta_s_loading)
        } else {
            (p.beta_c_unloading, p.beta_s_unloading)
        };
        let inv_beta = 1.0 / (bc + d * bs).max(1e-9);
        // Not the platform's exp (glibc picks an FMA or SSE2 one at run time): a record must
        // verify bit for bit on any CPU.
        let e = super::detmath::exp(-s.abs() * inv_beta);
        let de_dd = e * inv_beta * (-s.signum() + s.abs() * bs * inv_beta);
        let um = FrictionEval {
            force: env + (self.h_prev - env) * e,
            slope: denv * (1.0 - e) + (self.h_prev - env) * de_dd,
        };
        let h = if p.v_viscous <= 0.0 {
            um
        } else {
            let vv = p.v_viscous;
            let (w, dw_dv) = step5(v.abs(), 0.1 * vv, 0.0, vv, 1.0, self.inv_visc_w);
            let dw = dw_dv * v.signum() * self.inv_dt;
            FrictionEval {
                force: w * um.force + (1.0 - w) * visc.force,
                slope: w * um.slope + (1.0 - w) * visc.slope + dw * (um.force - visc.force),
            }
        };
        FrictionEval {
            force: f_el + h.force,
            slope: k_el + h.slope,
        }
    }

    /// Accepts the step: `friction` is the friction part h of the force produced.
    pub fn commit(&mut self, d: f64, friction: f64) {
        self.d_prev = d;
        self.h_prev = friction;
        self.started = true;
    }
}

/// Damper force from a table of force \[N\] against deflection rate [m/s].
#[derive(Debug, Clone)]
pub struct Damper {
    table: Table,
    /// Multiplies the table's force (a live-tuning parameter; 1 as configured).
    pub scale: f64,
    /// 1 / dt [1/s].
    inv_dt: f64,
    z_prev: f64,
    started: bool,
}

impl Damper {
    /// A damper with force \[N\] over deflection rate \[m/s\] at step `dt` \[s\].
    pub fn new(table: Table, dt: f64) -> Self {
        Self {
            table,
            scale: 1.0,
            inv_dt: 1.0 / dt,
            z_prev: 0.0,
            started: false,
        }
    }
    /// Back to rest: the next step sees no rate.
    pub fn reset(&mut self) {
        self.started = false;
        self.z_prev = 0.0;
    }
    /// Force and d force / d z at deflection `z` (backward difference over one step).
    pub fn eval(&self, z: f64) -> (f64, f64) {
        if !self.started {
            return (0.0, 0.0);
        }
        let (f, k) = self.table.eval((z - self.z_prev) * self.inv_dt);
        (f * self.scale, k * self.scale * self.inv_dt)
    }
    /// Takes `z` \[m\] as the last deflection, after a step is accepted.
    pub fn commit(&mut self, z: f64) {
        self.z_prev = z;
        self.started = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_sign_has_unit_slope_over_v_limit_at_rest() {
        let vl = 0.1;
        let sign = SmoothSign::new(vl);
        let (a, da) = sign.eval(0.0);
        assert_eq!(a, 0.0);
        // 1.875 / 1.85 — the seed's "scaled over 1.85 to obtain a unit slope".
        assert!((da * vl - 1.875 / 1.85).abs() < 1e-12);
        assert_eq!(sign.eval(1.0).0, 1.0);
        assert_eq!(sign.eval(-1.0).0, -1.0);
    }
}
