//! Temporal filtering: a constant-velocity Kalman filter per scalar (position, shape
//! coefficients) and slerp smoothing with constant-angular-velocity extrapolation for the
//! rotation (the paper: slerp for rotation, Kalman for weights and position).

use crate::math::Quat;

/// A constant-velocity Kalman filter of one scalar: state `[x, v]`, white-noise acceleration of
/// spectral density `q` (units^2 / s^3), measurement noise variance `r` (units^2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kalman1 {
    /// Value.
    pub x: f32,
    /// Rate, units per second.
    pub v: f32,
    p: [[f32; 2]; 2],
    q: f32,
    r: f32,
}

impl Kalman1 {
    /// Starts at measurement `z` with zero rate (variance `r` on the value, a wide one on the
    /// rate).
    pub fn new(z: f32, q: f32, r: f32) -> Kalman1 {
        Kalman1 {
            x: z,
            v: 0.0,
            p: [[r, 0.0], [0.0, 100.0 * r.max(1e-6)]],
            q,
            r,
        }
    }

    /// Advances by `dt` seconds.
    pub fn predict(&mut self, dt: f32) {
        let dt = dt.clamp(0.0, 1.0);
        self.x += self.v * dt;
        let [[a, b], [c, d]] = self.p;
        // F P F^T with F = [[1, dt], [0, 1]].
        let a2 = a + dt * (b + c) + dt * dt * d;
        let b2 = b + dt * d;
        let c2 = c + dt * d;
        let q = self.q;
        self.p = [
            [a2 + q * dt.powi(3) / 3.0, b2 + q * dt * dt / 2.0],
            [c2 + q * dt * dt / 2.0, d + q * dt],
        ];
    }

    /// The normalised innovation squared `y^2 / S` that measurement `z` would have after
    /// advancing by `dt` seconds, the filter left as it is.
    pub fn innovation_after(&self, dt: f32, z: f32) -> f32 {
        let mut k = *self;
        k.predict(dt);
        let y = z - k.x;
        let s = k.p[0][0] + k.r;
        if !(s.is_finite() && s > 0.0 && y.is_finite()) {
            return 0.0;
        }
        y * y / s
    }

    /// Fuses measurement `z`; returns the normalised innovation squared `y^2 / S`.
    pub fn update(&mut self, z: f32) -> f32 {
        let y = z - self.x;
        let s = self.p[0][0] + self.r;
        if !(s.is_finite() && s > 0.0 && y.is_finite()) {
            return 0.0;
        }
        let k0 = self.p[0][0] / s;
        let k1 = self.p[1][0] / s;
        self.x += k0 * y;
        self.v += k1 * y;
        let [[a, b], [c, d]] = self.p;
        self.p = [[(1.0 - k0) * a, (1.0 - k0) * b], [c - k1 * a, d - k1 * b]];
        y * y / s
    }
}

/// Rotation smoothing: each measurement is blended in by slerp with factor `alpha` (1: no
/// smoothing); between measurements the rotation is extrapolated at the angular velocity of the
/// last two filtered measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationFilter {
    /// Current estimate.
    pub q: Quat,
    /// Rotation per second (as a relative rotation over one second), camera frame.
    omega: Quat,
    at: f64,
    alpha: f32,
}

impl RotationFilter {
    /// Starts at `q`, time `t` seconds.
    pub fn new(q: Quat, t: f64, alpha: f32) -> RotationFilter {
        RotationFilter {
            q,
            omega: Quat::identity(),
            at: t,
            alpha: alpha.clamp(0.01, 1.0),
        }
    }

    /// The angular velocity, radians per second about a camera-frame axis (the rotation vector
    /// of one second's rotation).
    pub fn angular_velocity(&self) -> crate::math::Vec3 {
        self.omega.scaled_axis()
    }

    /// The extrapolated rotation at time `t`.
    pub fn at(&self, t: f64) -> Quat {
        let dt = (t - self.at).clamp(0.0, 0.5) as f32;
        self.omega.powf(dt) * self.q
    }

    /// Fuses measurement `m` at time `t`; returns the angle between the prediction and `m`,
    /// degrees.
    pub fn update(&mut self, m: Quat, t: f64) -> f32 {
        let pred = self.at(t);
        let innovation = pred.angle_to(&m).to_degrees();
        let new = pred.slerp(&m, self.alpha);
        let dt = (t - self.at) as f32;
        if dt > 1e-4 {
            let delta = new * self.q.inverse();
            // Per second; extrapolation is capped at 0.5 s in `at`.
            self.omega = delta.powf(1.0 / dt);
        }
        self.q = new;
        self.at = t;
        innovation
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kalman_tracks_a_ramp_and_smooths_noise() {
        let mut k = Kalman1::new(0.0, 1.0, 0.01);
        let mut rng = crate::rng::Rng::new(1, 0);
        let mut err = 0.0;
        for i in 1..200 {
            let t = i as f32 / 30.0;
            k.predict(1.0 / 30.0);
            k.update(0.5 * t + 0.1 * rng.normal());
            if i > 100 {
                err += (k.x - 0.5 * t).powi(2);
            }
        }
        // Filtered error below the measurement noise (s.d. 0.1, variance 0.01).
        assert!(err / 99.0 < 0.004, "{}", err / 99.0);
        assert!((k.v - 0.5).abs() < 0.2, "{}", k.v);
    }

    #[test]
    fn the_innovation_ahead_is_the_updates_and_leaves_the_filter() {
        let mut k = Kalman1::new(1.0, 0.5, 4e-6);
        for i in 1..10 {
            k.predict(1.0 / 30.0);
            k.update(1.0 + 0.01 * i as f32);
        }
        let before = k;
        let ahead = k.innovation_after(1.0 / 30.0, 1.5);
        assert_eq!(k, before);
        k.predict(1.0 / 30.0);
        assert_eq!(k.update(1.5), ahead);
        // A jump of 5 cm in a frame is far outside the gate; the next step of the ramp is not.
        assert!(ahead > 100.0, "{ahead}");
        assert!(before.innovation_after(1.0 / 30.0, 1.1) < 1.0);
    }

    #[test]
    fn rotation_filter_extrapolates_constant_spin() {
        let axis = nalgebra::Vector3::z_axis();
        let rot = |t: f64| Quat::from_axis_angle(&axis, 0.8 * t as f32);
        let mut f = RotationFilter::new(rot(0.0), 0.0, 1.0);
        for i in 1..10 {
            let t = i as f64 / 15.0;
            f.update(rot(t), t);
        }
        let t = 10.0 / 15.0;
        let e = f.at(t).angle_to(&rot(t)).to_degrees();
        assert!(e < 0.05, "{e}");
        // Held, not extrapolated, beyond half a second.
        assert!(f.at(t + 5.0).angle_to(&f.at(t + 0.5)).to_degrees() < 1e-3);
    }
}
