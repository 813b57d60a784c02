//! The traffic simulation of one scene at 20 Hz: vehicles follow their lanes with the Intelligent
//! Driver Model, slow down for curves, stop at red lights and stop signs, reserve their path
//! through a junction before entering it (so crossing and merging movements never overlap), yield
//! to oncoming traffic when turning left, and stop for pedestrians on zebra crossings. Pedestrians
//! walk the pedestrian network and cross only when every approaching vehicle can stop comfortably.
//! The ego is one of the vehicles, with kinematic-bicycle lateral dynamics ([`EgoDynamics`]).
//! Everything is sequential and seeded, so a run is a pure function of its setup.

use std::collections::BTreeSet;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::agent::Driver;
use super::arc_path::Pose2;
use super::ego::EgoDynamics;
use super::pedestrian::{Walker, turn_angle};
use super::signal::SignalState;
use super::town::{Control, PedEdgeKind, Town, Turn};
use super::track::{
    AgentSpec, AgentState, AgentTrack, EGO_CENTER_AHEAD, EGO_SIZE, EgoState, SIM_DT, SimOutput,
};

/// How far ahead vehicles look for leaders, stops and curves (m).
const LOOKAHEAD: f64 = 90.0;
/// Deceleration a pedestrian expects approaching vehicles to manage (m/s²).
const PED_SAFE_DECEL: f64 = 1.2;
/// Comfortable deceleration used to plan for curves (m/s²).
const CURVE_DECEL: f64 = 1.5;
/// Length over which a cyclist moves between a bike lane (free shoulder) and the lane (m).
const BIKE_TAPER: f64 = 8.0;
/// A cyclist is back in the lane this far before the lane's stop position (m).
const BIKE_MERGED_BEFORE: f64 = 4.0;

/// The lateral offset of the bike lane beside road lane `lane`: its free (no parking) shoulder,
/// when the lane is the outer one.
pub fn bike_lane(town: &Town, lane: usize) -> Option<f64> {
    match town.lanes[lane].kind {
        super::town::LaneKind::Road { road, dir, index } => {
            let r = &town.roads[road];
            (index + 1 == r.lanes_per_dir && r.shoulder > 0.0 && !r.parking[dir])
                .then(|| -(super::town::LANE_WIDTH + r.shoulder) / 2.0)
        }
        super::town::LaneKind::Connector { .. } => None,
    }
}

/// Where a cyclist on `lane` starts leaving its bike lane (lane arc length).
fn merge_start(town: &Town, lane: usize) -> f64 {
    let l = &town.lanes[lane];
    l.stop.map_or(l.center.length(), |st| st.s) - BIKE_MERGED_BEFORE - BIKE_TAPER
}

/// A vehicle to place at the start of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSetup {
    /// The agent.
    pub spec: AgentSpec,
    /// Driving style.
    pub driver: Driver,
    /// Starting lane.
    pub lane: usize,
    /// Arc length of the box centre on the lane.
    pub s: f64,
    /// Initial speed (m/s).
    pub v: f64,
    /// Route-choice seed.
    pub seed: u64,
    /// Probability of turning at an intersection.
    pub turn_bias: f64,
}

/// The ego at the start of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct EgoSetup {
    /// Starting road lane.
    pub lane: usize,
    /// Arc length of the rear axle on the lane.
    pub s_axle: f64,
    /// Initial speed (m/s).
    pub v: f64,
    /// Route-choice seed.
    pub seed: u64,
    /// Probability of turning at an intersection.
    pub turn_bias: f64,
    /// The route's first lanes (starting with `lane`); later lanes are chosen while driving.
    pub route: Vec<usize>,
}

/// A walker to place at the start of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkerSetup {
    /// The agent.
    pub spec: AgentSpec,
    /// Pedestrian-network edge.
    pub edge: usize,
    /// Walking direction.
    pub forward: bool,
    /// Distance along the edge.
    pub s: f64,
    /// Preferred speed (m/s).
    pub speed: f64,
    /// Offset to the right of the walking direction (m).
    pub lateral: f64,
    /// Route-choice seed.
    pub seed: u64,
}

/// An agent that never moves (parked vehicles, standing pedestrians, cones, barriers).
#[derive(Debug, Clone, PartialEq)]
pub struct StaticSetup {
    /// The agent.
    pub spec: AgentSpec,
    /// Its pose.
    pub pose: AgentState,
}

/// Everything a run starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSetup {
    /// The ego.
    pub ego: EgoSetup,
    /// Moving vehicles.
    pub vehicles: Vec<VehicleSetup>,
    /// Walking pedestrians.
    pub walkers: Vec<WalkerSetup>,
    /// Static agents.
    pub statics: Vec<StaticSetup>,
    /// Scene time of the first step (s; negative: warm-up before the first keyframe).
    pub t_begin: f64,
    /// Number of steps.
    pub steps: usize,
}

#[derive(Debug, Clone)]
struct Vehicle {
    spec: AgentSpec,
    driver: Driver,
    len: f64,
    route: Vec<usize>,
    start: Vec<f64>,
    cur: usize,
    s: f64,
    v: f64,
    a: f64,
    committed: Vec<usize>,
    wait_since: Option<f64>,
    rng: ChaCha8Rng,
    turn_bias: f64,
    ego: Option<EgoDynamics>,
    rider: bool,
}

impl Vehicle {
    fn center(&self) -> f64 {
        self.start[self.cur] + self.s
    }

    fn route_len(&self, town: &Town) -> f64 {
        match (self.start.last(), self.route.last()) {
            (Some(s), Some(&l)) => s + town.lanes[l].center.length(),
            _ => 0.0,
        }
    }

    fn extend(&mut self, town: &Town) {
        while self.route_len(town) - self.center() < LOOKAHEAD + 60.0 {
            let Some(&last) = self.route.last() else {
                return;
            };
            let next = &town.lanes[last].next;
            let pick = if next.len() == 1 {
                next[0]
            } else {
                let cyclist = self.spec.kind.is_cycle() && self.driver.max_speed < 8.0;
                let w: Vec<f64> = next
                    .iter()
                    .map(|&c| match town.lanes[c].turn() {
                        Turn::Straight => 1.0 - self.turn_bias,
                        Turn::Left if cyclist => 0.02,
                        Turn::Left | Turn::Right => self.turn_bias / 2.0,
                    })
                    .collect();
                let total: f64 = w.iter().sum();
                let mut x = self.rng.random_range(0.0..total.max(1e-9));
                let mut pick = next[next.len() - 1];
                for (i, wi) in w.iter().enumerate() {
                    if x < *wi {
                        pick = next[i];
                        break;
                    }
                    x -= wi;
                }
                pick
            };
            let s0 = self.route_len(town);
            self.route.push(pick);
            self.start.push(s0);
        }
    }

    /// Lateral offset on route piece `k` at lane arc length `s`: the driver's own offset, or for a
    /// cyclist the bike lane with tapers at both ends.
    fn lateral_at(&self, town: &Town, k: usize, s: f64) -> f64 {
        let base = self.driver.lateral;
        if !self.rider {
            return base;
        }
        let lane = self.route[k];
        let Some(off) = bike_lane(town, lane) else {
            return base;
        };
        let f_in = (s / BIKE_TAPER).clamp(0.0, 1.0);
        let f_out = ((merge_start(town, lane) + BIKE_TAPER - s) / BIKE_TAPER).clamp(0.0, 1.0);
        let f = f_in.min(f_out);
        base + (off - base) * f * f * (3.0 - 2.0 * f)
    }

    /// Whether the vehicle rides in a bike lane now (out of the cars' way).
    fn in_bike_lane(&self, town: &Town) -> bool {
        self.rider && self.lateral_at(town, self.cur, self.s) < -2.2
    }

    /// Route pose at route arc length `s` of the lane centre (lateral offset applied).
    fn route_pose(&self, town: &Town, s: f64) -> Pose2 {
        let i = match self.start.partition_point(|&x| x <= s) {
            0 => 0,
            k => k - 1,
        };
        let local = s - self.start[i];
        town.lane_pose(self.route[i], local, self.lateral_at(town, i, local))
    }

    /// Moves `ground` metres along the vehicle's own (offset) path. On an arc of curvature κ a
    /// path offset by d is (1 − κ·d) times as long as the centreline, so the centreline arc length
    /// advances by `ground / (1 − κ·d)`, piece by piece.
    fn drive(&mut self, town: &Town, mut ground: f64) {
        for _ in 0..64 {
            let lane = &town.lanes[self.route[self.cur]];
            let len = lane.center.length();
            let factor = (1.0
                - lane.center.curvature_at(self.s) * self.lateral_at(town, self.cur, self.s))
            .clamp(0.5, 2.0);
            // Stay on one constant-curvature stretch per pass.
            let seg_end = lane.center.segment_end(self.s).min(len);
            let to_end = (seg_end - self.s).max(0.0) * factor;
            if ground <= to_end || (self.cur + 1 >= self.route.len() && seg_end >= len) {
                self.s += ground / factor;
                return;
            }
            ground -= to_end;
            self.s = seg_end;
            if seg_end >= len - 1e-12 && self.cur + 1 < self.route.len() {
                self.s -= len;
                self.cur += 1;
            } else {
                self.s += 1e-9;
            }
        }
    }
}

/// IDM acceleration behind a leader `gap` metres ahead moving at `v_lead`.
fn idm(d: &Driver, v: f64, v0: f64, gap: f64, v_lead: f64) -> f64 {
    let free = 1.0 - (v / v0.max(0.1)).powi(4);
    let s_star = d.min_gap
        + (v * d.headway + v * (v - v_lead) / (2.0 * (d.accel * d.decel).sqrt())).max(0.0);
    let g = gap.max(0.05);
    d.accel * (free - (s_star / g).powi(2))
}

/// Acceleration to stop with the front `gap` metres ahead: none when far, then a constant-
/// deceleration profile that ends 0.5 m before the obstacle.
fn stop_accel(d: &Driver, v: f64, gap: f64) -> f64 {
    let g = gap - 0.5;
    if g <= 1e-3 {
        // At the obstacle: stop within this step.
        return -(v / SIM_DT).min(8.0);
    }
    let need = v * v / (2.0 * g);
    if need < d.decel {
        -d.decel * (need / d.decel).powi(2)
    } else {
        -need
    }
}

struct Sim<'a> {
    town: &'a Town,
    t: f64,
    veh: Vec<Vehicle>,
    walkers: Vec<Walker>,
    reservations: Vec<Vec<usize>>,
    busy: Vec<usize>,
    occ: Vec<Vec<(f64, usize)>>,
    ped_occ: Vec<Vec<(f64, usize)>>,
    forced: usize,
}

/// Runs a scene. Agents whose id is in `excluded` are left out entirely.
pub fn simulate(town: &Town, setup: &SceneSetup, excluded: &BTreeSet<usize>) -> SimOutput {
    let mut veh = vec![ego_vehicle(town, setup)];
    veh.extend(
        setup
            .vehicles
            .iter()
            .filter(|v| !excluded.contains(&v.spec.id))
            .map(scene_vehicle),
    );
    let walkers: Vec<Walker> = setup
        .walkers
        .iter()
        .filter(|w| !excluded.contains(&w.spec.id))
        .map(|w| scene_walker(town, w))
        .collect();
    let mut sim = Sim {
        town,
        t: setup.t_begin,
        veh,
        walkers,
        reservations: vec![Vec::new(); town.lanes.len()],
        busy: vec![0; town.crossings.len()],
        occ: vec![Vec::new(); town.lanes.len()],
        ped_occ: vec![Vec::new(); town.ped_edges.len() * 2],
        forced: 0,
    };
    for v in sim.veh.iter_mut() {
        v.extend(town);
    }
    let mut ego_states = Vec::with_capacity(setup.steps);
    let mut tracks: Vec<Vec<AgentState>> =
        vec![Vec::with_capacity(setup.steps); sim.veh.len() - 1 + sim.walkers.len()];
    for step in 0..setup.steps {
        sim.t = setup.t_begin + step as f64 * SIM_DT;
        sim.record(&mut ego_states, &mut tracks);
        if step + 1 < setup.steps {
            sim.step();
        }
    }
    let agents = agent_tracks(&sim, tracks, setup, excluded);
    let ego = &sim.veh[0];
    let total = ego.route_len(town);
    let ego_route = (0..=(total.floor() as usize))
        .map(|s| {
            let p = ego.route_pose(town, s as f64);
            [p.x, p.y]
        })
        .collect();
    SimOutput {
        t_begin: setup.t_begin,
        ego: ego_states,
        agents,
        forced_entries: sim.forced,
        ego_route,
    }
}

/// The ego vehicle at the scene's start: on its route (or its start lane alone), with the
/// kinematic dynamics.
fn ego_vehicle(town: &Town, setup: &SceneSetup) -> Vehicle {
    let ego_spec = AgentSpec {
        id: usize::MAX,
        kind: super::agent::AgentKind::Car,
        size: EGO_SIZE,
        look: super::agent::Look::for_agent(
            super::agent::AgentKind::Car,
            &mut ChaCha8Rng::seed_from_u64(0),
        ),
        parked: false,
    };
    let e = &setup.ego;
    let route = if e.route.first() == Some(&e.lane) {
        e.route.clone()
    } else {
        vec![e.lane]
    };
    let mut acc = 0.0;
    let start = route
        .iter()
        .map(|&l| {
            let s0 = acc;
            acc += town.lanes[l].center.length();
            s0
        })
        .collect();
    Vehicle {
        spec: ego_spec,
        driver: Driver::ego(),
        len: EGO_SIZE[0],
        route,
        start,
        cur: 0,
        s: e.s_axle + EGO_CENTER_AHEAD,
        v: e.v,
        a: 0.0,
        committed: Vec::new(),
        wait_since: None,
        rng: ChaCha8Rng::seed_from_u64(e.seed),
        turn_bias: e.turn_bias,
        rider: false,
        ego: Some(EgoDynamics {
            pose: town.lane_pose(e.lane, e.s_axle, 0.0),
            steer: 0.0,
            route_s: e.s_axle,
            odometer: 0.0,
        }),
    }
}

/// A vehicle of the scene setup at its start.
fn scene_vehicle(v: &VehicleSetup) -> Vehicle {
    Vehicle {
        spec: v.spec,
        driver: v.driver,
        len: v.spec.size[0],
        route: vec![v.lane],
        start: vec![0.0],
        cur: 0,
        s: v.s,
        v: v.v,
        a: 0.0,
        committed: Vec::new(),
        wait_since: None,
        rng: ChaCha8Rng::seed_from_u64(v.seed),
        turn_bias: v.turn_bias,
        rider: v.spec.kind == super::agent::AgentKind::Bicycle,
        ego: None,
    }
}

/// A pedestrian of the scene setup at its start.
fn scene_walker(town: &Town, w: &WalkerSetup) -> Walker {
    let (_, h) = super::pedestrian::pose_on(town, w.edge, w.forward, w.s, w.lateral);
    Walker {
        spec: w.spec,
        edge: w.edge,
        forward: w.forward,
        s: w.s,
        v: w.speed * 0.8,
        v_des: w.speed,
        lateral: w.lateral,
        next: None,
        on_crossing: None,
        yaw: h,
        rng: ChaCha8Rng::seed_from_u64(w.seed),
    }
}

/// The recorded tracks of the vehicles and pedestrians, then the statics, ordered by agent id.
fn agent_tracks(
    sim: &Sim<'_>,
    tracks: Vec<Vec<AgentState>>,
    setup: &SceneSetup,
    excluded: &BTreeSet<usize>,
) -> Vec<AgentTrack> {
    let mut agents: Vec<AgentTrack> = Vec::new();
    for (i, states) in tracks.into_iter().enumerate() {
        let spec = if i + 1 < sim.veh.len() {
            sim.veh[i + 1].spec
        } else {
            sim.walkers[i + 1 - sim.veh.len()].spec
        };
        agents.push(AgentTrack { spec, states });
    }
    for s in setup
        .statics
        .iter()
        .filter(|s| !excluded.contains(&s.spec.id))
    {
        agents.push(AgentTrack {
            spec: s.spec,
            states: vec![s.pose],
        });
    }
    agents.sort_by_key(|a| a.spec.id);
    agents
}

impl Sim<'_> {
    fn record(&self, ego: &mut Vec<EgoState>, tracks: &mut [Vec<AgentState>]) {
        let town = self.town;
        let e = &self.veh[0];
        if let Some(d) = &e.ego {
            ego.push(EgoState {
                x: d.pose.x,
                y: d.pose.y,
                yaw: d.pose.yaw,
                v: e.v,
                a: e.a,
                kappa: d.kappa(),
                steer: d.steer,
                odometer: d.odometer,
                indicator: self.indicator(0),
                route_s: d.route_s,
            });
        }
        for (i, v) in self.veh.iter().enumerate().skip(1) {
            let p = v.route_pose(town, v.center());
            tracks[i - 1].push(AgentState {
                x: p.x,
                y: p.y,
                yaw: p.yaw,
                v: v.v,
            });
        }
        let base = self.veh.len() - 1;
        for (k, w) in self.walkers.iter().enumerate() {
            tracks[base + k].push(w.state(town));
        }
    }

    /// Turn indicator of vehicle `i`: the turn of the next connector within 40 m.
    fn indicator(&self, i: usize) -> i8 {
        let v = &self.veh[i];
        let me = v.center();
        for k in v.cur..v.route.len() {
            if v.start[k] - me > 40.0 {
                break;
            }
            let lane = &self.town.lanes[v.route[k]];
            if lane.junction().is_some() {
                return match lane.turn() {
                    Turn::Left => 1,
                    Turn::Right => -1,
                    Turn::Straight => 0,
                };
            }
        }
        0
    }

    fn step(&mut self) {
        let town = self.town;
        for l in self.occ.iter_mut() {
            l.clear();
        }
        for (i, v) in self.veh.iter().enumerate() {
            self.occ[v.route[v.cur]].push((v.s, i));
        }
        for l in self.occ.iter_mut() {
            l.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        for l in self.ped_occ.iter_mut() {
            l.clear();
        }
        for (i, w) in self.walkers.iter().enumerate() {
            self.ped_occ[w.edge * 2 + usize::from(w.forward)].push((w.s, i));
        }
        for l in self.ped_occ.iter_mut() {
            l.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }

        let n = self.veh.len();
        let mut acc = Vec::with_capacity(n);
        for i in 0..n {
            self.release(i);
            self.junction_logic(i);
            acc.push(self.vehicle_accel(i));
        }
        let wacc: Vec<f64> = (0..self.walkers.len())
            .map(|k| self.walker_accel(k))
            .collect();
        // Integrate.
        for (i, v) in self.veh.iter_mut().enumerate() {
            let a = acc[i];
            v.a = a;
            if let Some(mut d) = v.ego {
                let target_s = d.route_s + EgoDynamics::lookahead(v.v);
                let target = v.route_pose(town, target_s).pos();
                let route = |s: f64| v.route_pose(town, s);
                let nv = d.step(v.v, a, SIM_DT, target, route);
                v.v = nv;
                v.ego = Some(d);
                // The body centre's route position follows the axle's projection.
                let c = d.route_s + EGO_CENTER_AHEAD;
                while v.cur + 1 < v.route.len() && c >= v.start[v.cur + 1] {
                    v.cur += 1;
                }
                v.s = c - v.start[v.cur];
            } else {
                let tau = if a < 0.0 && v.v + a * SIM_DT < 0.0 {
                    -v.v / a
                } else {
                    SIM_DT
                };
                let ground = (v.v * tau + 0.5 * a * tau * tau).max(0.0);
                v.drive(town, ground);
                v.v = (v.v + a * SIM_DT).max(0.0);
            }
            v.extend(town);
        }
        for (k, w) in self.walkers.iter_mut().enumerate() {
            let a = wacc[k];
            let tau = if a < 0.0 && w.v + a * SIM_DT < 0.0 {
                -w.v / a
            } else {
                SIM_DT
            };
            w.s += (w.v * tau + 0.5 * a * tau * tau).max(0.0);
            w.v = (w.v + a * SIM_DT).max(0.0);
            while w.s > w.edge_len(town) {
                w.s -= w.edge_len(town);
                let next = match w.next.take() {
                    Some(nx) => nx,
                    None => w.choose_next(town),
                };
                if let PedEdgeKind::Crossing(c) = town.ped_edges[w.edge].kind
                    && w.on_crossing == Some(c)
                {
                    self.busy[c] = self.busy[c].saturating_sub(1);
                    w.on_crossing = None;
                }
                if let PedEdgeKind::Crossing(c) = town.ped_edges[next.0].kind
                    && w.on_crossing != Some(c)
                {
                    // Entered without a decision (very short approach): claim it now.
                    self.busy[c] += 1;
                    w.on_crossing = Some(c);
                }
                w.edge = next.0;
                w.forward = next.1;
            }
            w.turn_body(town, SIM_DT);
        }
    }

    /// Drops reservations of connectors the vehicle's rear has left.
    fn release(&mut self, i: usize) {
        let town = self.town;
        let v = &self.veh[i];
        let rear = v.center() - v.len / 2.0;
        let mut keep = Vec::new();
        let mut dropped = Vec::new();
        for &c in &v.committed {
            let idx = v
                .route
                .iter()
                .enumerate()
                .skip(v.cur.saturating_sub(3))
                .find(|(_, l)| **l == c)
                .map(|(k, _)| k);
            let passed = match idx {
                Some(k) => rear > v.start[k] + town.lanes[c].center.length() + 0.5,
                None => true,
            };
            if passed {
                dropped.push(c)
            } else {
                keep.push(c)
            }
        }
        for c in dropped {
            self.reservations[c].retain(|&x| x != i);
        }
        self.veh[i].committed = keep;
    }

    /// The next connector on vehicle `i`'s route that it has not yet entered: `(route index,
    /// distance from the front to the entry point)`.
    fn next_connector(&self, i: usize) -> Option<(usize, f64)> {
        let v = &self.veh[i];
        let front = v.center() + v.len / 2.0;
        for k in v.cur..v.route.len() {
            if v.start[k] - v.center() > LOOKAHEAD {
                break;
            }
            let lane = &self.town.lanes[v.route[k]];
            if lane.junction().is_none() {
                continue;
            }
            if k == v.cur {
                return None;
            }
            let prev = &self.town.lanes[v.route[k - 1]];
            let entry = match prev.stop {
                Some(st) => v.start[k - 1] + st.s,
                None => v.start[k],
            };
            return Some((k, entry - front));
        }
        None
    }

    fn junction_logic(&mut self, i: usize) {
        let Some((k, dist)) = self.next_connector(i) else {
            self.veh[i].wait_since = None;
            return;
        };
        let c = self.veh[i].route[k];
        if self.veh[i].committed.contains(&c) {
            return;
        }
        let v = self.veh[i].v;
        let d = self.veh[i].driver;
        let s_star = d.min_gap + v * d.headway + v * v / (2.0 * (d.accel * d.decel).sqrt());
        if dist < 3.0 && v < 0.3 {
            if self.veh[i].wait_since.is_none() {
                self.veh[i].wait_since = Some(self.t);
            }
        } else if dist > 3.0 {
            self.veh[i].wait_since = None;
        }
        let range = (v * v / (2.0 * 2.0)).max(s_star) + 8.0;
        if dist > range {
            return;
        }
        if self.may_enter(i, k, dist) {
            self.reservations[c].push(i);
            self.veh[i].committed.push(c);
            self.veh[i].wait_since = None;
        } else if dist < -1.0 && self.veh[i].v > 2.0 {
            // Overran the stop position at speed: it cannot stop in the junction any more.
            self.reservations[c].push(i);
            self.veh[i].committed.push(c);
            self.forced += 1;
        }
    }

    /// Whether vehicle `i` may enter the junction lane `route[k]`, `dist` ahead: its control
    /// (signal, all-way stop) lets it go, no conflicting lane is reserved, a left turn has no
    /// oncoming vehicle to yield to, there is room on the way out and the crossings are clear.
    fn may_enter(&self, i: usize, k: usize, dist: f64) -> bool {
        let town = self.town;
        let me = &self.veh[i];
        let c = me.route[k];
        let lane = &town.lanes[c];
        let Some(j) = lane.junction() else {
            return true;
        };
        let from = me.route[k - 1];
        let out = lane.next.first().copied().unwrap_or(c);
        self.control_allows(i, from, c, j, dist)
            && !lane
                .conflicts
                .iter()
                .any(|&x| self.reservations[x].iter().any(|&o| o != i))
            && !self.left_turn_must_yield(i, c, j)
            && self.room_behind(i, c, out)
            && self.crossings_clear(from, out)
    }

    /// The junction's control for vehicle `i` coming from lane `from` onto `c`, `dist` ahead: a
    /// signal it can pass (green long enough, or too close to stop), or its turn at an all-way
    /// stop (first come, first served among conflicting movements).
    fn control_allows(&self, i: usize, from: usize, c: usize, j: usize, dist: f64) -> bool {
        let town = self.town;
        let me = &self.veh[i];
        let lane = &town.lanes[c];
        let arm = town.lanes[from].stop.map(|s| s.arm);
        match &town.junctions[j].control {
            Control::Signal(plan) => {
                let Some(arm) = arm else { return false };
                let (state, left) = plan.state(arm, self.t);
                let can_stop = me.v * me.v / (2.0 * 3.0) < dist.max(0.0);
                match state {
                    SignalState::Green => {
                        left + plan.amber >= dist.max(0.0) / me.v.max(2.0) || !can_stop
                    }
                    SignalState::Amber => !can_stop,
                    SignalState::Red => false,
                }
            }
            Control::AllWayStop => {
                let Some(since) = me.wait_since else {
                    return false;
                };
                if self.t - since < 1.0 {
                    return false;
                }
                for (o, other) in self.veh.iter().enumerate() {
                    if o == i {
                        continue;
                    }
                    let Some(os) = other.wait_since else { continue };
                    let earlier = os < since || (os == since && o < i);
                    if !earlier {
                        continue;
                    }
                    if let Some((ok, _)) = self.next_connector(o) {
                        let oc = other.route[ok];
                        if lane.conflicts.contains(&oc) {
                            return false;
                        }
                    }
                }
                true
            }
            Control::None => true,
        }
    }

    /// Whether vehicle `i`'s left turn onto `c` at signalised junction `j` must yield to an
    /// oncoming vehicle about to enter with right of way.
    fn left_turn_must_yield(&self, i: usize, c: usize, j: usize) -> bool {
        let town = self.town;
        let lane = &town.lanes[c];
        let Control::Signal(plan) = &town.junctions[j].control else {
            return false;
        };
        if lane.turn() != Turn::Left {
            return false;
        }
        for &x in &lane.conflicts {
            if town.lanes[x].turn() == Turn::Left {
                continue;
            }
            for (o, other) in self.veh.iter().enumerate() {
                if o == i || other.committed.contains(&x) {
                    continue;
                }
                let Some((ok, od)) = self.next_connector(o) else {
                    continue;
                };
                if other.route[ok] != x || od > (other.v * 4.5).max(12.0) {
                    continue;
                }
                let oarm = town.lanes[other.route[ok - 1]].stop.map(|s| s.arm);
                if let Some(oa) = oarm
                    && plan.state(oa, self.t).0 != SignalState::Red
                {
                    return true;
                }
            }
        }
        false
    }

    /// Room for vehicle `i` behind the last slow vehicle on `c` and on the way out `out`.
    fn room_behind(&self, i: usize, c: usize, out: usize) -> bool {
        let me = &self.veh[i];
        let lane = &self.town.lanes[c];
        for &l in [c, out].iter() {
            for &(s, o) in &self.occ[l] {
                if o == i {
                    continue;
                }
                let other = &self.veh[o];
                let base = if l == c { 0.0 } else { lane.center.length() };
                if base + s - other.len / 2.0 < me.len + 4.0 + lane.center.length() && other.v < 2.0
                {
                    return false;
                }
            }
        }
        true
    }

    /// Nobody on the zebra crossings between the stop line (end of `from`) and the way out
    /// (start of `out`).
    fn crossings_clear(&self, from: usize, out: usize) -> bool {
        let town = self.town;
        for &l in [from, out].iter() {
            for lc in &town.lanes[l].crossings {
                let near = if l == from {
                    lc.s0 > town.lanes[from].center.length() - 12.0
                } else {
                    lc.s0 < 12.0
                };
                if near && self.busy[lc.crossing] > 0 {
                    return false;
                }
            }
        }
        true
    }

    fn vehicle_accel(&self, i: usize) -> f64 {
        let town = self.town;
        let me = &self.veh[i];
        let d = me.driver;
        let lane = &town.lanes[me.route[me.cur]];
        let v0 = (lane.speed_limit * d.speed_factor).min(d.max_speed);
        let center = me.center();
        let front = center + me.len / 2.0;
        let mut a = d.accel * (1.0 - (me.v / v0.max(0.1)).powi(4));
        // Leader.
        if let Some((gap, vl)) = self.leader(i) {
            a = a.min(idm(&d, me.v, v0, gap, vl));
        }
        // A cyclist leaving its bike lane waits for a gap in the lane.
        if me.rider && bike_lane(town, me.route[me.cur]).is_some() {
            let ms = merge_start(town, me.route[me.cur]);
            let front = me.s + me.len / 2.0;
            if front < ms && front > ms - 12.0 {
                // Cars alongside, close behind (by time) or queued where it would merge.
                let blocked = self.occ[me.route[me.cur]].iter().any(|&(so, o)| {
                    let other = &self.veh[o];
                    o != i
                        && !other.rider
                        && so > me.s - other.len / 2.0 - 9.0 - 2.5 * other.v
                        && so < ms + BIKE_TAPER + other.len / 2.0 + 2.0
                });
                if blocked {
                    a = a.min(stop_accel(&d, me.v, ms - front + 0.5));
                }
            }
        }
        // Junction entry.
        if let Some((k, dist)) = self.next_connector(i)
            && !me.committed.contains(&me.route[k])
        {
            a = a.min(stop_accel(&d, me.v, dist + 0.5));
        }
        // Zebra crossings with pedestrians.
        for k in me.cur..me.route.len() {
            if me.start[k] - center > LOOKAHEAD {
                break;
            }
            for lc in &town.lanes[me.route[k]].crossings {
                if self.busy[lc.crossing] == 0 {
                    continue;
                }
                let gap = me.start[k] + lc.s0 - 1.5 - front;
                if gap > -0.3 {
                    a = a.min(stop_accel(&d, me.v, gap + 0.5));
                }
            }
        }
        // Curves and lower limits ahead.
        let mut v_allow = f64::INFINITY;
        for k in me.cur..me.route.len() {
            let base = me.start[k] - center;
            if base > LOOKAHEAD {
                break;
            }
            let l = &town.lanes[me.route[k]];
            let lim = (l.speed_limit * d.speed_factor).min(d.max_speed);
            v_allow = v_allow.min((lim * lim + 2.0 * CURVE_DECEL * base.max(0.0)).sqrt());
            let mut acc_len = 0.0;
            for seg in l.center.segs() {
                let dist = base + acc_len;
                acc_len += seg.len;
                if base + acc_len < 0.0 || seg.kappa.abs() < 1e-4 {
                    continue;
                }
                let vc = (d.lateral_accel / seg.kappa.abs()).sqrt();
                v_allow = v_allow.min((vc * vc + 2.0 * CURVE_DECEL * dist.max(0.0)).sqrt());
            }
        }
        if v_allow.is_finite() {
            let ac = if me.v > v_allow {
                -CURVE_DECEL * (me.v / v_allow).powi(2)
            } else {
                d.accel * (1.0 - (me.v / v_allow).powi(4))
            };
            a = a.min(ac);
        }
        let b_max = if me.ego.is_some() { 4.0 } else { 7.0 };
        a.clamp(-b_max, d.accel)
    }

    /// Nearest vehicle ahead along the route: `(bumper-to-bumper gap, its speed)`.
    fn leader(&self, i: usize) -> Option<(f64, f64)> {
        let town = self.town;
        let me = &self.veh[i];
        let center = me.center();
        let mine_in_bike_lane = me.in_bike_lane(town);
        let mut best: Option<(f64, f64)> = None;
        for k in me.cur..me.route.len() {
            let base = me.start[k] - center;
            if base > LOOKAHEAD {
                break;
            }
            let lane_id = me.route[k];
            let mut consider = |l: usize, max_s: f64| {
                for &(s, o) in &self.occ[l] {
                    if o == i || s > max_s || (k == me.cur && l == lane_id && s <= me.s) {
                        continue;
                    }
                    if k == me.cur && l != lane_id && s + 0.0 <= me.s - 0.5 {
                        continue;
                    }
                    let other = &self.veh[o];
                    // Cars pass cyclists in bike lanes; a cyclist there only follows cyclists.
                    let beside = if mine_in_bike_lane {
                        !other.rider
                    } else {
                        other.in_bike_lane(town)
                    };
                    if beside {
                        continue;
                    }
                    let gap = base + s - (me.len + other.len) / 2.0;
                    if best.is_none_or(|(g, _)| gap < g) {
                        best = Some((gap, other.v));
                    }
                    break;
                }
            };
            consider(lane_id, f64::INFINITY);
            for &sib in &town.lanes[lane_id].siblings {
                consider(sib, 15.0);
            }
            if best.is_some() {
                break;
            }
        }
        best
    }

    fn walker_accel(&mut self, k: usize) -> f64 {
        let town = self.town;
        let len = self.walkers[k].edge_len(town);
        if self.walkers[k].next.is_none() {
            let nx = self.walkers[k].choose_next(town);
            self.walkers[k].next = Some(nx);
        }
        let Some(next) = self.walkers[k].next else {
            return 0.0;
        };
        let w = &self.walkers[k];
        let remaining = len - w.s;
        let mut vt = w.v_des;
        let cur = (w.edge, w.forward);
        if remaining < 3.0 && turn_angle(town, cur, next) > 1.0 {
            vt = vt.min(0.45 + 0.5 * remaining);
        }
        if let PedEdgeKind::Crossing(c) = town.ped_edges[next.0].kind
            && w.on_crossing != Some(c)
            && remaining < 2.0
        {
            if self.ped_may_cross(c, w.v_des) {
                self.busy[c] += 1;
                self.walkers[k].on_crossing = Some(c);
            } else {
                let g = (remaining - 0.3).max(0.0);
                vt = vt.min((2.0 * 1.0 * g).sqrt());
            }
        }
        let w = &self.walkers[k];
        let slot = &self.ped_occ[w.edge * 2 + usize::from(w.forward)];
        if let Some(&(s, o)) = slot.iter().find(|(s, o)| *s > w.s && *o != k) {
            let gap = s - w.s - (w.spec.size[0] + self.walkers[o].spec.size[0]) / 2.0;
            vt = vt
                .min(((gap - 0.4) * 1.2).max(0.0))
                .min(self.walkers[o].v + (gap - 0.8).max(0.0));
        }
        ((vt - w.v) / SIM_DT).clamp(-2.5, 1.0)
    }

    /// Whether a pedestrian may step onto crossing `c` now.
    fn ped_may_cross(&self, c: usize, speed: f64) -> bool {
        let town = self.town;
        let cr = &town.crossings[c];
        let need = town.ped_edges[cr.ped_edge].path.length() / speed.max(0.5) + 2.0;
        if let Some((j, arm)) = cr.junction_arm
            && let Control::Signal(plan) = &town.junctions[j].control
        {
            let (state, left) = plan.state(arm, self.t);
            if state != SignalState::Red || left < need {
                return false;
            }
        }
        for v in &self.veh {
            let front = v.center() + v.len / 2.0;
            let rear = v.center() - v.len / 2.0;
            for k in v.cur..(v.cur + 4).min(v.route.len()) {
                for lc in &town.lanes[v.route[k]].crossings {
                    if lc.crossing != c {
                        continue;
                    }
                    let p0 = v.start[k] + lc.s0 - 1.5;
                    let p1 = v.start[k] + lc.s1;
                    if front > p0 - 0.3 && rear < p1 + 0.5 {
                        return false;
                    }
                    let dist = p0 - front;
                    if dist > 0.0 && v.v * v.v / (2.0 * PED_SAFE_DECEL) > (dist - 1.0).max(0.0) {
                        return false;
                    }
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A follower behind a leader that brakes to a stop, integrated with the simulation step.
    fn follow(v_follow: f64, gap0: f64, leader_decel: f64) -> (f64, f64) {
        let d = Driver::ego();
        let (mut xf, mut vf) = (0.0, v_follow);
        let (mut xl, mut vl) = (gap0, 10.0);
        let mut min_gap = f64::INFINITY;
        let mut max_decel: f64 = 0.0;
        for _ in 0..1200 {
            let a = idm(&d, vf, 12.0, xl - xf, vl).clamp(-8.0, d.accel);
            max_decel = max_decel.max(-a);
            xf += (vf * SIM_DT + 0.5 * a * SIM_DT * SIM_DT).max(0.0);
            vf = (vf + a * SIM_DT).max(0.0);
            xl += (vl * SIM_DT - 0.5 * leader_decel * SIM_DT * SIM_DT).max(0.0);
            vl = (vl - leader_decel * SIM_DT).max(0.0);
            min_gap = min_gap.min(xl - xf);
        }
        (min_gap, max_decel)
    }

    #[test]
    fn idm_keeps_gaps_behind_braking_leaders() {
        for (v, gap, b) in [
            (10.0, 30.0, 2.0),
            (12.0, 25.0, 3.0),
            (8.0, 15.0, 1.0),
            (12.0, 60.0, 6.0),
        ] {
            let (min_gap, max_decel) = follow(v, gap, b);
            assert!(
                min_gap > 1.0,
                "v {v} gap {gap} leader -{b}: min gap {min_gap}"
            );
            assert!(max_decel < 6.0, "v {v} gap {gap}: decel {max_decel}");
        }
        // Standing still behind a stopped leader at about the standstill gap.
        let (min_gap, _) = follow(0.0, 10.0, 100.0);
        assert!(min_gap > Driver::ego().min_gap * 0.9);
    }

    #[test]
    fn stop_profile_ends_at_the_line() {
        let d = Driver::ego();
        let (mut x, mut v) = (0.0, 10.0);
        let line = 40.0;
        let mut worst: f64 = 0.0;
        for _ in 0..400 {
            let a = stop_accel(&d, v, line - x).max(-8.0).min(d.accel);
            worst = worst.max(-a);
            let tau = if a < 0.0 && v + a * SIM_DT < 0.0 {
                -v / a
            } else {
                SIM_DT
            };
            x += (v * tau + 0.5 * a * tau * tau).max(0.0);
            v = (v + a * SIM_DT).max(0.0);
        }
        assert!(v < 1e-9, "still moving at {v}");
        assert!(x <= line - 0.4 && x > line - 1.0, "stopped at {x}");
        assert!(worst < 2.6, "peak deceleration {worst}");
    }
}
