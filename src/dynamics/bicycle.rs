//! Kinematic bicycle model of one vehicle (paper eq. 5) and its linearisation (eqs. 6-9).
//!
//! State x = (s, v, y, psi): s along the corridor (m), speed v (m/s), lateral offset y (m,
//! positive left), heading psi relative to the corridor tangent (rad, counter-clockwise).
//! Control u = (a, delta_f): acceleration (m/s^2) and front-wheel steering angle (rad).
//! The corridor is treated as straight, as the paper does in its Frenet formulation.

use nalgebra::{Matrix4, Matrix4x2, Vector2, Vector4};

/// One vehicle's state x = (s, v, y, psi) in (m, m/s, m, rad).
pub type State = Vector4<f64>;
/// One vehicle's control u = (a, delta_f) in (m/s^2, rad).
pub type Control = Vector2<f64>;

/// Distances from the centre of gravity to the axles (paper Fig. 4).
///
/// The default is a typical mid-size passenger car: wheelbase 2.8 m with the centre of gravity
/// slightly ahead of the middle, l_f = 1.2 m, l_r = 1.6 m (e.g. sedans of 4.7-4.9 m length have
/// 2.7-2.9 m wheelbases).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VehicleGeometry {
    /// Centre of gravity to front axle, l_f (m). Default 1.2.
    pub l_f: f64,
    /// Centre of gravity to rear axle, l_r (m). Default 1.6.
    pub l_r: f64,
}

impl Default for VehicleGeometry {
    fn default() -> Self {
        Self { l_f: 1.2, l_r: 1.6 }
    }
}

impl VehicleGeometry {
    /// Wheelbase l_f + l_r (m).
    pub fn wheelbase(&self) -> f64 {
        self.l_f + self.l_r
    }
}

/// Right-hand side of the nonlinear kinematic bicycle model, eq. 5:
/// s' = v cos(psi + phi), y' = v sin(psi + phi), psi' = v / l_r sin(phi), v' = a,
/// phi = atan(l_r / (l_r + l_f) tan(delta_f)).
pub(crate) fn derivative(geom: &VehicleGeometry, x: &State, u: &Control) -> State {
    let (v, psi) = (x[1], x[3]);
    let phi = (geom.l_r / geom.wheelbase() * u[1].tan()).atan();
    Vector4::new(v * (psi + phi).cos(), u[0], v * (psi + phi).sin(), v / geom.l_r * phi.sin())
}

/// Integrates eq. 5 over `dt` seconds with the control held constant (zero-order hold), using
/// the classical fourth-order Runge-Kutta scheme on sub-steps of at most 0.05 s.
///
/// RK4 keeps the integration error far below the linearisation error the planner accepts
/// (local error O(h^5)); sub-stepping keeps it accurate at 0.2 s planning steps and large
/// steering. Speed is not clamped: a caller that must not reverse clamps `a` itself.
pub fn step(geom: &VehicleGeometry, x: &State, u: &Control, dt: f64) -> State {
    let n_sub = ((dt / 0.05).ceil() as usize).max(1);
    let h = dt / n_sub as f64;
    let mut x = *x;
    for _ in 0..n_sub {
        let k1 = derivative(geom, &x, u);
        let k2 = derivative(geom, &(x + k1 * (h / 2.0)), u);
        let k3 = derivative(geom, &(x + k2 * (h / 2.0)), u);
        let k4 = derivative(geom, &(x + k3 * h), u);
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    x
}

/// Continuous-time state matrix A of the linearised bicycle model, eq. 8, at speed `v` (m/s):
/// s' = v, y' = v psi (small heading), v' and psi' have no state dependence.
///
/// Linearised with the small-angle assumption on phi and psi: cos -> 1, sin(psi + phi) -> psi,
/// sin(phi) -> phi, tan(delta) -> delta. Following the paper, the v*phi term of y' is dropped
/// (B has no entry from delta_f to y); its effect enters through psi within one step.
pub(crate) fn linear_a(v: f64) -> Matrix4<f64> {
    let mut a = Matrix4::zeros();
    a[(0, 1)] = 1.0;
    a[(2, 3)] = v;
    a
}

/// Continuous-time control matrix B of the linearised bicycle model, eq. 9, at speed `v` (m/s):
/// v' = a, psi' = v / (l_r + l_f) delta_f.
pub(crate) fn linear_b(geom: &VehicleGeometry, v: f64) -> Matrix4x2<f64> {
    let mut b = Matrix4x2::zeros();
    b[(1, 0)] = 1.0;
    b[(3, 1)] = v / geom.wheelbase();
    b
}

/// One step of the linearised model discretised as in eq. 13 (forward Euler,
/// x+ = (A dt + I) x + B dt u), with A and B evaluated at the linearisation speed `v_lin` (m/s).
pub fn step_linear(geom: &VehicleGeometry, x: &State, u: &Control, dt: f64, v_lin: f64) -> State {
    x + (linear_a(v_lin) * x + linear_b(geom, v_lin) * u) * dt
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_constant_acceleration_is_exact() {
        let g = VehicleGeometry::default();
        let x = step(&g, &State::new(0.0, 10.0, 1.0, 0.0), &Control::new(2.0, 0.0), 1.0);
        assert!((x[0] - 11.0).abs() < 1e-9, "s = v t + a t^2 / 2");
        assert!((x[1] - 12.0).abs() < 1e-12);
        assert!((x[2] - 1.0).abs() < 1e-12 && x[3].abs() < 1e-12);
    }

    #[test]
    fn constant_steering_follows_a_circle() {
        // Constant speed and steering: a circle of radius R = l_r / sin(phi) around the
        // centre of gravity's path; after a quarter turn the heading is pi / 2.
        let g = VehicleGeometry::default();
        let delta: f64 = 0.1;
        let phi = (g.l_r / g.wheelbase() * delta.tan()).atan();
        let r = g.l_r / phi.sin();
        let v = 10.0;
        let t_quarter = std::f64::consts::FRAC_PI_2 * r / v;
        let n = 200;
        let mut x = State::new(0.0, v, 0.0, -phi);
        for _ in 0..n {
            x = step(&g, &x, &Control::new(0.0, delta), t_quarter / n as f64);
        }
        assert!((x[3] + phi - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!((x[0] - r).abs() < 1e-6, "s = {} vs R = {}", x[0], r);
        assert!((x[2] - r).abs() < 1e-6, "y = {} vs R = {}", x[2], r);
    }

    #[test]
    fn linear_matrices_match_eqs_8_and_9() {
        let g = VehicleGeometry { l_f: 1.0, l_r: 1.5 };
        let a = linear_a(20.0);
        let b = linear_b(&g, 20.0);
        let mut a_hand = Matrix4::zeros();
        a_hand[(0, 1)] = 1.0;
        a_hand[(2, 3)] = 20.0;
        let mut b_hand = Matrix4x2::zeros();
        b_hand[(1, 0)] = 1.0;
        b_hand[(3, 1)] = 8.0;
        assert_eq!(a, a_hand);
        assert_eq!(b, b_hand);
    }

    /// Paper appendix: 2 s horizon at 0.2 s, a = 3 m/s^2, delta_f = 0.15 rad, v0 = 10 m/s.
    /// The paper reports a first-step L1 position error (|ds| + |dy|) of 0.14 m and more than
    /// 10 m of lateral displacement. We measure two linear models against eq. 5 (RK4):
    /// (a) the discrete model the planner uses, eq. 13's forward Euler x+ = (A dt + I) x + B dt u
    ///     with A, B at the step's initial speed: first step 0.33 m, because Euler moves y only
    ///     through psi_k, which is still 0 in the first step;
    /// (b) the continuous linear model of eqs. 6-9 integrated exactly over the step (A, B at the
    ///     current speed): first step 0.20 m, the same order as the paper's 0.14 m.
    /// Both values are asserted in narrow bands so a change in the model shows up here.
    #[test]
    fn linearisation_error_matches_paper_appendix() {
        let g = VehicleGeometry::default();
        let u = Control::new(3.0, 0.15);
        let dt = 0.2;
        let continuous_linear = |x: &State| -> State {
            let mut x = *x;
            let h = dt / 200.0;
            for _ in 0..200 {
                let f = |x: &State| linear_a(x[1]) * x + linear_b(&g, x[1]) * u;
                let k1 = f(&x);
                let k2 = f(&(x + k1 * (h / 2.0)));
                let k3 = f(&(x + k2 * (h / 2.0)));
                let k4 = f(&(x + k3 * h));
                x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            }
            x
        };
        let l1 = |a: &State, b: &State| (a[0] - b[0]).abs() + (a[2] - b[2]).abs();
        let x0 = State::new(0.0, 10.0, 0.0, 0.0);
        let (mut xn, mut xe, mut xc) = (x0, x0, x0);
        let (mut first_e, mut first_c) = (0.0, 0.0);
        for k in 0..10 {
            let v_lin = xe[1];
            xn = step(&g, &xn, &u, dt);
            xe = step_linear(&g, &xe, &u, dt, v_lin);
            xc = continuous_linear(&xc);
            if k == 0 {
                first_e = l1(&xn, &xe);
                first_c = l1(&xn, &xc);
            }
        }
        eprintln!(
            "linearisation (paper appendix case): nonlinear lateral displacement {:.2} m; \
             eq. 13 Euler: first-step L1 {first_e:.3} m, terminal {:.2} m; continuous linear \
             eqs. 6-9: first-step L1 {first_c:.3} m, terminal {:.2} m (paper: 0.14 m first step)",
            xn[2],
            l1(&xn, &xe),
            l1(&xn, &xc)
        );
        assert!(xn[2] > 10.0, "the appendix manoeuvre moves > 10 m laterally");
        assert!(first_e > 0.25 && first_e < 0.4, "Euler first-step L1 {first_e}");
        assert!(first_c > 0.07 && first_c < 0.25, "continuous first-step L1 {first_c}");
    }
}
