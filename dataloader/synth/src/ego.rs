//! The ego vehicle's lateral dynamics: a kinematic bicycle (rear-axle reference, the nuScenes ego
//! frame) steered by pure pursuit along its route, with a steering-rate limit. Within one
//! simulation step the steering angle and the acceleration are constant, so the motion is an exact
//! arc and the pose at any instant follows in closed form.

use glam::DVec2;
use momad_dataloader::portable_math::PortableMath;

use super::arc_path::{ArcSeg, Pose2};
use super::track::EGO_WHEELBASE;

/// Largest road-wheel steering angle (rad).
pub const MAX_STEER: f64 = 0.6;
/// Largest steering rate (rad/s, road wheel).
pub const MAX_STEER_RATE: f64 = 0.5;

/// Rear-axle pose, steering angle and progress along the route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoDynamics {
    /// Rear-axle pose.
    pub pose: Pose2,
    /// Road-wheel angle (rad).
    pub steer: f64,
    /// Arc length of the rear axle's projection on the route (m).
    pub route_s: f64,
    /// Distance driven (m).
    pub odometer: f64,
}

impl EgoDynamics {
    /// Curvature of the current steering angle.
    pub fn kappa(&self) -> f64 {
        self.steer.ptan() / EGO_WHEELBASE
    }

    /// Pure-pursuit lookahead distance for speed `v`.
    pub fn lookahead(v: f64) -> f64 {
        (0.6 * v + 2.5).clamp(3.5, 10.0)
    }

    /// One step of `dt` seconds at speed `v` with acceleration `a` (speed stops at 0), steering
    /// towards the route point `target` (global) with a rate limit. `route` maps an arc length to
    /// a route pose (for re-projecting the axle). Returns the new speed.
    pub fn step(
        &mut self,
        v: f64,
        a: f64,
        dt: f64,
        target: DVec2,
        route: impl Fn(f64) -> Pose2,
    ) -> f64 {
        let rel = target - self.pose.pos();
        let dist = rel.length().max(1e-3);
        let local = DVec2::new(rel.dot(self.pose.dir()), rel.dot(self.pose.left()));
        let alpha = local.y.patan2(local.x);
        let kappa_cmd = 2.0 * alpha.psin() / dist;
        let steer_cmd = (kappa_cmd * EGO_WHEELBASE)
            .patan()
            .clamp(-MAX_STEER, MAX_STEER);
        let d = (steer_cmd - self.steer).clamp(-MAX_STEER_RATE * dt, MAX_STEER_RATE * dt);
        self.steer = (self.steer + d).clamp(-MAX_STEER, MAX_STEER);
        let tau = if a < 0.0 && v + a * dt < 0.0 {
            -v / a
        } else {
            dt
        };
        let ds = (v * tau + 0.5 * a * tau * tau).max(0.0);
        let seg = ArcSeg {
            start: self.pose,
            kappa: self.kappa(),
            len: ds,
        };
        self.pose = seg.end();
        self.odometer += ds;
        // Re-project the axle onto the route (Newton on the along-track error).
        let mut s = self.route_s + ds;
        for _ in 0..4 {
            let p = route(s);
            s += (self.pose.pos() - p.pos()).dot(p.dir());
        }
        self.route_s = s.max(self.route_s);
        (v + a * dt).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arc_path::ArcPath;

    #[test]
    fn pure_pursuit_tracks_a_turn() {
        // Straight 30 m, then a left quarter circle of radius 12 m, then straight.
        let a = ArcSeg {
            start: Pose2::new(DVec2::ZERO, 0.0),
            kappa: 0.0,
            len: 30.0,
        };
        let b = ArcSeg {
            start: a.end(),
            kappa: 1.0 / 12.0,
            len: 12.0 * std::f64::consts::FRAC_PI_2,
        };
        let c = ArcSeg {
            start: b.end(),
            kappa: 0.0,
            len: 40.0,
        };
        let path = ArcPath::new(vec![a, b, c]);
        let mut e = EgoDynamics {
            pose: Pose2::new(DVec2::new(0.0, 0.4), 0.0),
            steer: 0.0,
            route_s: 0.0,
            odometer: 0.0,
        };
        let v = 5.0;
        let mut worst: f64 = 0.0;
        let mut max_lat: f64 = 0.0;
        for _ in 0..300 {
            let target = path.at(e.route_s + EgoDynamics::lookahead(v)).pos();
            e.step(v, 0.0, 0.05, target, |s| path.at(s));
            let p = path.at(e.route_s);
            worst = worst.max((e.pose.pos() - p.pos()).dot(p.left()).abs());
            max_lat = max_lat.max(v * v * e.kappa().abs());
        }
        assert!(worst < 0.6, "cross-track error {worst}");
        assert!(max_lat < 2.6, "lateral acceleration {max_lat}");
        assert!(e.route_s > 60.0);
        let end = path.end();
        assert!(e.pose.pos().distance(end.pos()) < 30.0);
    }
}
