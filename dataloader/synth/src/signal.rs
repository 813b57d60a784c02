//! Fixed-time traffic-light plans of the synthetic town's signalised intersections.

/// What a signal shows to the vehicles of one intersection arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignalState {
    /// Go.
    Green,
    /// Stop if you comfortably can.
    Amber,
    /// Stop.
    Red,
}

/// A cyclic plan: phases in order, each giving green to a set of arms, followed by amber and an
/// all-red clearance interval.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalPlan {
    /// Arm indices (of the junction) that are green in each phase; every arm is in exactly one phase.
    pub phases: Vec<Vec<usize>>,
    /// Green duration of each phase (s).
    pub green: Vec<f64>,
    /// Amber duration (s).
    pub amber: f64,
    /// All-red duration after each amber (s).
    pub all_red: f64,
    /// Cycle offset (s) so that neighbouring junctions are not synchronised.
    pub offset: f64,
}

impl SignalPlan {
    /// Cycle length (s).
    pub fn cycle(&self) -> f64 {
        self.green
            .iter()
            .map(|g| g + self.amber + self.all_red)
            .sum()
    }

    fn phase_of(&self, arm: usize) -> Option<usize> {
        self.phases.iter().position(|p| p.contains(&arm))
    }

    /// Start of phase `p` within the cycle.
    fn phase_start(&self, p: usize) -> f64 {
        self.green[..p]
            .iter()
            .map(|g| g + self.amber + self.all_red)
            .sum()
    }

    /// The state for `arm` at time `t` (s) and how long it lasts from `t` on. An arm outside every
    /// phase is always red.
    pub fn state(&self, arm: usize, t: f64) -> (SignalState, f64) {
        let cycle = self.cycle();
        let Some(p) = self.phase_of(arm) else {
            return (SignalState::Red, f64::INFINITY);
        };
        if cycle <= 0.0 {
            return (SignalState::Red, f64::INFINITY);
        }
        let tau = (t + self.offset).rem_euclid(cycle);
        let start = self.phase_start(p);
        let rel = (tau - start).rem_euclid(cycle);
        let g = self.green[p];
        if rel < g {
            (SignalState::Green, g - rel)
        } else if rel < g + self.amber {
            (SignalState::Amber, g + self.amber - rel)
        } else {
            (SignalState::Red, cycle - rel)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_alternate_and_never_overlap() {
        let plan = SignalPlan {
            phases: vec![vec![0, 2], vec![1, 3]],
            green: vec![10.0, 8.0],
            amber: 3.0,
            all_red: 2.0,
            offset: 4.0,
        };
        assert!((plan.cycle() - 28.0).abs() < 1e-12);
        let mut t = 0.0;
        while t < 60.0 {
            let a = plan.state(0, t).0;
            let b = plan.state(1, t).0;
            assert!(
                !(a != SignalState::Red && b != SignalState::Red),
                "conflicting greens at {t}"
            );
            assert_eq!(plan.state(0, t).0, plan.state(2, t).0);
            t += 0.1;
        }
        // At t = -4 the cycle starts: arm 0 green for 10 s.
        let (s, left) = plan.state(0, -4.0);
        assert_eq!(s, SignalState::Green);
        assert!((left - 10.0).abs() < 1e-9);
        let (s, left) = plan.state(1, -4.0);
        assert_eq!(s, SignalState::Red);
        assert!((left - 15.0).abs() < 1e-9, "{left}");
    }
}
