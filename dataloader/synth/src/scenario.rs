//! One scene of the synthetic world: where the ego starts, which agents populate the town
//! (moving traffic, parked cars, cyclists, walkers, standing pedestrians, a roadwork zone), the
//! simulation, the removal of agents that would touch the ego (the logged ego must be
//! collision-free), and scene curation: a turn-focused scene is re-drawn a few times until its ego
//! turns, as real datasets curate interesting drives.

use momad_dataloader::portable_math::PortableMath;
use std::collections::BTreeSet;

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::agent::{AgentKind, Driver, Look};
use super::error::SynthError;
use super::seed::stream;
use super::town::{LANE_WIDTH, LaneKind, PedEdgeKind, SIDEWALK_WIDTH, Town};
use super::track::{AgentSpec, AgentState, SIM_DT, SimOutput, ego_obb};
use super::traffic::{EgoSetup, SceneSetup, StaticSetup, VehicleSetup, WalkerSetup, simulate};
use momad_dataloader::classes::Command;

/// Seconds simulated before the first keyframe, so that traffic is in motion.
pub const WARMUP_S: f64 = 6.0;
/// Seconds simulated after the last keyframe (CAN bus margin).
pub const TAIL_S: f64 = 1.5;
/// Keyframe period (s).
pub const KEYFRAME_S: f64 = 0.5;
/// Future steps of the VAD command rule (3 s).
pub const COMMAND_STEPS: usize = 6;
/// Extra seconds simulated for turn-focused scenes, within which the scene's first keyframe is
/// chosen so that the turn falls inside the scene.
pub const MAX_SHIFT_S: f64 = 15.0;
/// Mounting of LIDAR_TOP in the ego frame (x forward, z up).
pub const LIDAR_MOUNT: [f64; 3] = [0.943, 0.0, 1.84];

/// A simulated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Simulation output (agents that would collide already removed).
    pub sim: SimOutput,
    /// Agents removed to keep the ego (and the traffic) collision-free.
    pub removed: usize,
    /// Candidate draws tried before this one was accepted.
    pub attempts: usize,
    /// Whether this scene was curated to contain a turn.
    pub turn_focused: bool,
}

/// Lateral offset (lidar x, right positive) of the lidar origin `steps` keyframes after keyframe
/// `k`, in the lidar frame of keyframe `k`.
pub fn lidar_lateral(sim: &SimOutput, k: usize, steps: usize) -> f64 {
    lateral_between(sim, k as f64 * KEYFRAME_S, (k + steps) as f64 * KEYFRAME_S)
}

/// Lateral offset (lidar x) of the lidar origin at scene time `t1` in the lidar frame at `t0`.
fn lateral_between(sim: &SimOutput, t0: f64, t1: f64) -> f64 {
    let e0 = sim.ego_at(t0);
    let e1 = sim.ego_at(t1);
    let mount = |e: &super::track::EgoState| {
        DVec2::new(e.x, e.y) + DVec2::new(e.yaw.pcos(), e.yaw.psin()) * LIDAR_MOUNT[0]
    };
    let d = mount(&e1) - mount(&e0);
    let (s, c) = e0.yaw.psin_cos();
    let ego_y = -s * d.x + c * d.y;
    -ego_y
}

/// VAD commands of the keyframes that have a full 3 s future in a scene of `frames` keyframes.
pub fn commands(sim: &SimOutput, frames: usize) -> Vec<Command> {
    (0..frames.saturating_sub(COMMAND_STEPS))
        .map(|k| Command::from_lateral(lidar_lateral(sim, k, COMMAND_STEPS)))
        .collect()
}

/// Whether any keyframe is "turning" by the Turning-split rule of `docs/frames.md`
/// (|X[5] − X[0]| ≥ `threshold` m).
pub fn has_turning_sample(sim: &SimOutput, frames: usize, threshold: f64) -> bool {
    (0..frames.saturating_sub(COMMAND_STEPS))
        .any(|k| (lidar_lateral(sim, k, 6) - lidar_lateral(sim, k, 1)).abs() >= threshold)
}

struct Spawner<'a> {
    town: &'a Town,
    rng: ChaCha8Rng,
    next_id: usize,
    setup: SceneSetup,
    /// Occupied intervals per lane: (s_lo, s_hi).
    taken: Vec<Vec<(f64, f64)>>,
    /// Static footprints already placed.
    statics: Vec<[DVec2; 4]>,
}

impl Spawner<'_> {
    fn id(&mut self) -> usize {
        self.next_id += 1;
        self.next_id - 1
    }

    fn spec(&mut self, kind: AgentKind, parked: bool) -> AgentSpec {
        let size = kind.sample_size(&mut self.rng);
        let look = Look::for_agent(kind, &mut self.rng);
        AgentSpec {
            id: self.id(),
            kind,
            size,
            look,
            parked,
        }
    }

    fn lane_free(&self, lane: usize, lo: f64, hi: f64) -> bool {
        self.taken[lane].iter().all(|&(a, b)| hi < a || lo > b)
    }

    fn static_free(&self, fp: &[DVec2; 4]) -> bool {
        let obb = footprint_obb(fp);
        self.statics
            .iter()
            .all(|o| !footprint_obb(o).footprints_overlap(&obb, 0.3))
    }

    fn road_lanes(&self) -> Vec<usize> {
        (0..self.town.lanes.len())
            .filter(|&l| matches!(self.town.lanes[l].kind, LaneKind::Road { .. }))
            .collect()
    }

    fn pick_weighted(&mut self, items: &[usize], weight: impl Fn(usize) -> f64) -> Option<usize> {
        let total: f64 = items.iter().map(|&i| weight(i)).sum();
        if total <= 0.0 {
            return None;
        }
        let mut x = self.rng.random_range(0.0..total);
        for &i in items {
            let w = weight(i);
            if x < w {
                return Some(i);
            }
            x -= w;
        }
        items.last().copied()
    }

    /// Places the ego; returns where it will be around the first keyframe. A turn-focused ego
    /// starts far enough back that, after the warm-up, it approaches an intersection where its
    /// route turns left or right.
    fn place_ego(&mut self, turn_focused: bool) -> Option<DVec2> {
        let town = self.town;
        let v = self.rng.random_range(3.0..8.5);
        let seed = self.rng.random();
        let turn_bias = if turn_focused { 0.8 } else { 0.45 };
        if turn_focused {
            let turning: Vec<usize> = self
                .road_lanes()
                .into_iter()
                .filter(|&l| {
                    town.lanes[l].stop.is_some()
                        && town.lanes[l]
                            .next
                            .iter()
                            .any(|&c| town.lanes[c].turn() != super::town::Turn::Straight)
                })
                .collect();
            if let Some(target) = self.pick_weighted(&turning, |l| town.lanes[l].center.length()) {
                let turns: Vec<usize> = town.lanes[target]
                    .next
                    .iter()
                    .copied()
                    .filter(|&c| town.lanes[c].turn() != super::town::Turn::Straight)
                    .collect();
                let turn = turns[self.rng.random_range(0..turns.len())];
                let stop = town.lanes[target].stop.map_or(0.0, |st| st.s);
                // Distance to cover: the warm-up at roughly the initial speed plus a short approach.
                let mut need =
                    self.rng.random_range(5.0..35.0) + v * super::scenario::WARMUP_S * 0.85;
                let mut route = vec![target, turn];
                let mut lane = target;
                // Room to stop before the line from the initial speed.
                let margin = 4.0 + v * v / 4.0;
                let mut avail = stop - margin;
                let mut hops = 0;
                while need > avail {
                    need -= avail.max(0.0);
                    let prev = &town.lanes[lane].prev;
                    if prev.is_empty() || hops > 6 {
                        return None;
                    }
                    let conn = prev[self.rng.random_range(0..prev.len())];
                    need = (need - town.lanes[conn].center.length()).max(0.0);
                    let Some(&before) = town.lanes[conn].prev.first() else {
                        return None;
                    };
                    route.insert(0, conn);
                    route.insert(0, before);
                    lane = before;
                    avail = town.lanes[before]
                        .stop
                        .map_or(town.lanes[before].center.length(), |st| st.s)
                        - margin;
                    hops += 1;
                }
                let s = (avail - need).max(2.0);
                self.taken[lane].push((s - 12.0, s + 14.0));
                self.setup.ego = EgoSetup {
                    lane,
                    s_axle: s,
                    v,
                    seed,
                    turn_bias,
                    route,
                };
                return Some(town.lane_pose(target, stop, 0.0).pos());
            }
        }
        let lanes: Vec<usize> = self
            .road_lanes()
            .into_iter()
            .filter(|&l| town.lanes[l].center.length() > 30.0)
            .collect();
        let lane = self.pick_weighted(&lanes, |l| town.lanes[l].center.length())?;
        let len = town.lanes[lane].center.length();
        let s = match town.lanes[lane].stop {
            Some(st) => self.rng.random_range(2.0..(st.s - 6.0).max(2.5)),
            None => self.rng.random_range(2.0..(len - 8.0)),
        };
        self.taken[lane].push((s - 12.0, s + 14.0));
        self.setup.ego = EgoSetup {
            lane,
            s_axle: s,
            v,
            seed,
            turn_bias,
            route: vec![lane],
        };
        Some(town.lane_pose(lane, s, 0.0).pos())
    }

    fn place_vehicles(&mut self, count: usize, near: Option<(DVec2, f64)>) {
        self.place_vehicles_of(count, near, None);
    }

    /// Moving vehicles on road lanes (`near`: only lanes whose middle is within a radius of a
    /// point; `only`: force one kind; bicycles always ride in outer lanes).
    fn place_vehicles_of(
        &mut self,
        count: usize,
        near: Option<(DVec2, f64)>,
        only: Option<AgentKind>,
    ) {
        let town = self.town;
        let lanes: Vec<usize> = self
            .road_lanes()
            .into_iter()
            .filter(|&l| {
                near.is_none_or(|(p, r)| {
                    town.lanes[l]
                        .center
                        .at(town.lanes[l].center.length() / 2.0)
                        .pos()
                        .distance(p)
                        < r
                })
            })
            .collect();
        for _ in 0..count {
            let Some(lane) = self.pick_weighted(&lanes, |l| town.lanes[l].center.length()) else {
                return;
            };
            let LaneKind::Road { road, index, .. } = town.lanes[lane].kind else {
                continue;
            };
            let outer = index + 1 == town.roads[road].lanes_per_dir;
            let r: f64 = self.rng.random();
            let kind = if let Some(k) = only {
                if k == AgentKind::Bicycle && !outer {
                    continue;
                }
                k
            } else if r < 0.72 {
                AgentKind::Car
            } else if r < 0.80 {
                AgentKind::Truck
            } else if r < 0.85 {
                AgentKind::Bus
            } else if r < 0.91 {
                AgentKind::Motorcycle
            } else if outer {
                AgentKind::Bicycle
            } else {
                AgentKind::Car
            };
            let spec = self.spec(kind, false);
            let len = town.lanes[lane].center.length();
            let half = spec.size[0] / 2.0;
            if len < spec.size[0] + 8.0 {
                continue;
            }
            // Never between the stop line and the junction.
            let end = town.lanes[lane].stop.map_or(len, |st| st.s - 1.0);
            if end - half - 2.0 <= half + 2.0 {
                continue;
            }
            let s = self.rng.random_range((half + 2.0)..(end - half - 2.0));
            if !self.lane_free(lane, s - half - 6.0, s + half + 6.0) {
                continue;
            }
            self.taken[lane].push((s - half, s + half));
            let driver = Driver::for_kind(kind, &mut self.rng);
            let v0 = (town.lanes[lane].speed_limit * driver.speed_factor).min(driver.max_speed);
            // Slow enough to stop comfortably before the stop line ahead.
            let room = (end - s - half - 1.0).max(0.0);
            let v = (v0 * self.rng.random_range(0.3..0.85)).min((2.0 * 1.5 * room).sqrt());
            let seed = self.rng.random();
            self.setup.vehicles.push(VehicleSetup {
                spec,
                driver,
                lane,
                s,
                v,
                seed,
                turn_bias: 0.5,
            });
        }
    }

    /// Parked vehicles along the shoulders that allow parking; `avoid` are (road, dir, s0, s1)
    /// stretches kept free (roadworks).
    fn place_parked(&mut self, occupancy: f64, avoid: &[(usize, usize, f64, f64)]) {
        let town = self.town;
        for (ri, road) in town.roads.iter().enumerate() {
            if road.shoulder <= 0.0 {
                continue;
            }
            let travel_len = road.reference.length();
            for dir in 0..2 {
                if !road.parking[dir] {
                    continue;
                }
                let travel = road.travel_reference(dir);
                let lateral = -(road.lanes_per_dir as f64 * LANE_WIDTH + road.shoulder / 2.0);
                let mut s = 9.0 + self.rng.random_range(0.0..4.0);
                while s < travel_len - 9.0 {
                    let r: f64 = self.rng.random();
                    let kind = if r < 0.86 {
                        AgentKind::Car
                    } else if r < 0.93 {
                        AgentKind::Truck
                    } else {
                        AgentKind::Trailer
                    };
                    let spec = self.spec(kind, true);
                    let l = spec.size[0];
                    let (lo, hi) = (s, s + l);
                    let blocked = road.crossings.iter().any(|&c| {
                        let cr = &town.crossings[c];
                        let (a, b) = (
                            road.travel_s(dir, cr.s_ref[0]),
                            road.travel_s(dir, cr.s_ref[1]),
                        );
                        hi > a.min(b) - 7.0 && lo < a.max(b) + 4.0
                    }) || avoid
                        .iter()
                        .any(|&(r, d, a, b)| r == ri && d == dir && hi > a - 3.0 && lo < b + 3.0)
                        || hi > travel_len - 9.0
                        || spec.size[1] > road.shoulder - 0.06;
                    if !blocked && self.rng.random_bool(occupancy) {
                        let slack = ((road.shoulder - spec.size[1]) / 2.0 - 0.02).max(0.0);
                        let mid = travel
                            .at((lo + hi) / 2.0)
                            .shifted(lateral + self.rng.random_range(-slack..=slack));
                        let yaw = mid.yaw + self.rng.random_range(-0.03..0.03);
                        let pose = AgentState {
                            x: mid.x,
                            y: mid.y,
                            yaw,
                            v: 0.0,
                        };
                        self.statics.push(
                            super::obb::Obb::standing(mid.pos(), 0.0, spec.size, yaw).footprint(),
                        );
                        self.setup.statics.push(StaticSetup { spec, pose });
                        s = hi + self.rng.random_range(0.8..5.0);
                    } else {
                        self.next_id -= 1;
                        s += self.rng.random_range(2.0..7.0);
                    }
                }
            }
        }
    }

    /// A roadwork zone on a shoulder near `center`: cones along the lane edge, barriers at the
    /// kerb, workers between them and a construction vehicle parked after the zone. Returns the
    /// stretch it occupies.
    fn place_roadwork(&mut self, center: DVec2) -> Option<(usize, usize, f64, f64)> {
        let town = self.town;
        let candidates: Vec<usize> = (0..town.roads.len())
            .filter(|&r| {
                let road = &town.roads[r];
                road.shoulder > 0.0
                    && road.reference.length() > 50.0
                    && road
                        .reference
                        .at(road.reference.length() / 2.0)
                        .pos()
                        .distance(center)
                        < 160.0
            })
            .collect();
        if candidates.is_empty() {
            return None;
        }
        let ri = candidates[self.rng.random_range(0..candidates.len())];
        let road = &town.roads[ri];
        // Only on a parking shoulder (free shoulders are bike lanes).
        let dirs: Vec<usize> = (0..2).filter(|&d| road.parking[d]).collect();
        if dirs.is_empty() {
            return None;
        }
        let dir = dirs[self.rng.random_range(0..dirs.len())];
        let travel = road.travel_reference(dir);
        let len = travel.length();
        let zone = self.rng.random_range(14.0..26.0);
        if len < zone + 30.0 {
            return None;
        }
        let s0 = self.rng.random_range(12.0..(len - zone - 16.0));
        // Keep zebra crossings (and the construction vehicle after the zone) clear.
        let blocked = road.crossings.iter().any(|&c| {
            let cr = &town.crossings[c];
            let (a, b) = (
                road.travel_s(dir, cr.s_ref[0]),
                road.travel_s(dir, cr.s_ref[1]),
            );
            s0 + zone + 14.0 > a.min(b) - 4.0 && s0 - 3.0 < a.max(b) + 4.0
        });
        if blocked {
            return None;
        }
        let edge = road.lanes_per_dir as f64 * LANE_WIDTH;
        let mut s = s0;
        while s <= s0 + zone {
            let spec = self.spec(AgentKind::Cone, false);
            let p = travel.at(s).shifted(-(edge + 0.45));
            self.push_static(spec, p.pos(), p.yaw);
            s += self.rng.random_range(2.5..4.0);
        }
        let n_barriers = self.rng.random_range(2..5usize);
        for b in 0..n_barriers {
            let spec = self.spec(AgentKind::Barrier, false);
            let sb = s0 + zone * (b as f64 + 0.5) / n_barriers as f64;
            let p = travel.at(sb).shifted(-(edge + road.shoulder - 0.4));
            self.push_static(spec, p.pos(), p.yaw + std::f64::consts::FRAC_PI_2);
        }
        for _ in 0..self.rng.random_range(1..4usize) {
            let spec = self.spec(AgentKind::Worker, false);
            let p = travel
                .at(self.rng.random_range(s0..s0 + zone))
                .shifted(-(edge + 1.45));
            let yaw = self.rng.random_range(-3.1..3.1);
            self.push_static(spec, p.pos(), yaw);
        }
        if self.rng.random_bool(0.6) {
            let spec = self.spec(AgentKind::ConstructionVehicle, true);
            let sv = s0 + zone + 2.0 + spec.size[0] / 2.0;
            if sv + spec.size[0] / 2.0 < len - 8.0 {
                let p = travel.at(sv).shifted(-(edge + road.shoulder / 2.0));
                self.push_static(spec, p.pos(), p.yaw);
            } else {
                self.next_id -= 1;
            }
        }
        Some((ri, dir, s0 - 2.0, s0 + zone + 12.0))
    }

    fn push_static(&mut self, spec: AgentSpec, p: DVec2, yaw: f64) {
        let fp = super::obb::Obb::standing(p, 0.0, spec.size, yaw).footprint();
        self.statics.push(fp);
        self.setup.statics.push(StaticSetup {
            spec,
            pose: AgentState {
                x: p.x,
                y: p.y,
                yaw,
                v: 0.0,
            },
        });
    }

    fn place_walkers(&mut self, per_km: f64) {
        let town = self.town;
        let edges: Vec<usize> = (0..town.ped_edges.len())
            .filter(|&e| !matches!(town.ped_edges[e].kind, PedEdgeKind::Crossing(_)))
            .collect();
        let total: f64 = edges.iter().map(|&e| town.ped_edges[e].path.length()).sum();
        let count = (total / 1000.0 * per_km).round() as usize;
        let mut placed: Vec<(usize, bool, f64)> = Vec::new();
        for _ in 0..count {
            let Some(edge) = self.pick_weighted(&edges, |e| town.ped_edges[e].path.length()) else {
                return;
            };
            let len = town.ped_edges[edge].path.length();
            if len < 2.0 {
                continue;
            }
            let kind = if self.rng.random_bool(0.12) {
                AgentKind::Child
            } else {
                AgentKind::Adult
            };
            let forward = self.rng.random_bool(0.5);
            let s = self.rng.random_range(0.5..(len - 0.5));
            if placed
                .iter()
                .any(|&(e, f, q)| e == edge && f == forward && (q - s).abs() < 1.6)
            {
                continue;
            }
            placed.push((edge, forward, s));
            let spec = self.spec(kind, false);
            let speed = if kind == AgentKind::Child {
                self.rng.random_range(0.9..1.4)
            } else {
                self.rng.random_range(1.0..1.65)
            };
            let lateral = self.rng.random_range(0.3..0.65);
            let seed = self.rng.random();
            self.setup.walkers.push(WalkerSetup {
                spec,
                edge,
                forward,
                s,
                speed,
                lateral,
                seed,
            });
        }
    }

    /// Pedestrians standing on the building side of sidewalks, and a few sidewalk barriers.
    fn place_standing(&mut self, count: usize, barriers: usize, near: DVec2) {
        let town = self.town;
        let edges: Vec<usize> = (0..town.ped_edges.len())
            .filter(|&e| {
                matches!(town.ped_edges[e].kind, PedEdgeKind::Sidewalk { .. })
                    && town.ped_edges[e].path.at(0.0).0.distance(near) < 250.0
            })
            .collect();
        if edges.is_empty() {
            return;
        }
        for k in 0..count + barriers {
            let edge = edges[self.rng.random_range(0..edges.len())];
            let PedEdgeKind::Sidewalk { side, .. } = town.ped_edges[edge].kind else {
                continue;
            };
            let path = &town.ped_edges[edge].path;
            if path.length() < 4.0 {
                continue;
            }
            let s = self.rng.random_range(1.0..path.length() - 1.0);
            let (p, h) = path.at(s);
            let out = DVec2::new(-h.psin(), h.pcos()) * f64::from(side);
            if k < count {
                let kind = if self.rng.random_bool(0.1) {
                    AgentKind::Child
                } else {
                    AgentKind::Adult
                };
                let spec = self.spec(kind, false);
                let pos = p + out * 1.55;
                let fp = super::obb::Obb::standing(pos, 0.0, spec.size, h).footprint();
                if self.static_free(&fp) {
                    let yaw = self.rng.random_range(-3.1..3.1);
                    self.push_static(spec, pos, yaw);
                } else {
                    self.next_id -= 1;
                }
            } else {
                let kind = if self.rng.random_bool(0.7) {
                    AgentKind::Barrier
                } else {
                    AgentKind::Cone
                };
                let spec = self.spec(kind, false);
                let pos = p + out * (SIDEWALK_WIDTH / 2.0 - 0.3);
                let yaw = if kind == AgentKind::Barrier {
                    h + std::f64::consts::FRAC_PI_2
                } else {
                    h
                };
                let fp = super::obb::Obb::standing(pos, 0.0, spec.size, yaw).footprint();
                if self.static_free(&fp) {
                    self.push_static(spec, pos, yaw);
                } else {
                    self.next_id -= 1;
                }
            }
        }
    }
}

fn footprint_obb(fp: &[DVec2; 4]) -> super::obb::Obb {
    let c = (fp[0] + fp[1] + fp[2] + fp[3]) / 4.0;
    let ex = fp[0] - fp[3];
    let ey = fp[1] - fp[0];
    let yaw = ex.y.patan2(ex.x);
    super::obb::Obb::standing(c, 0.0, [ex.length(), ey.length(), 1.0], yaw)
}

/// Draws the agents and the ego of one scene candidate (`None` when the ego cannot be placed).
pub fn draw(
    town: &Town,
    seed: u64,
    scene: usize,
    attempt: usize,
    frames: usize,
    turn_focused: bool,
) -> Option<SceneSetup> {
    let t_last = (frames - 1) as f64 * KEYFRAME_S;
    let extra = if turn_focused { MAX_SHIFT_S } else { 0.0 };
    let steps = ((WARMUP_S + t_last + TAIL_S + extra) / SIM_DT).round() as usize + 1;
    let rng = stream(seed, "scene", (scene as u64) << 8 | attempt as u64);
    let empty = SceneSetup {
        ego: EgoSetup {
            lane: 0,
            s_axle: 0.0,
            v: 0.0,
            seed: 0,
            turn_bias: 0.0,
            route: Vec::new(),
        },
        vehicles: Vec::new(),
        walkers: Vec::new(),
        statics: Vec::new(),
        t_begin: -WARMUP_S,
        steps,
    };
    let mut sp = Spawner {
        town,
        rng,
        next_id: 0,
        setup: empty,
        taken: vec![Vec::new(); town.lanes.len()],
        statics: Vec::new(),
    };
    let ego = sp.place_ego(turn_focused)?;
    let density = sp.rng.random_range(9.0..18.0);
    let n = (town.road_lane_length() / 1000.0 * density).round() as usize;
    sp.place_vehicles(n, None);
    let extra = sp.rng.random_range(6..16usize);
    sp.place_vehicles(extra, Some((ego, 120.0)));
    // Two-wheelers are rare in the mix; make sure some ride near the ego.
    let bikes = sp.rng.random_range(1..5usize);
    sp.place_vehicles_of(bikes, Some((ego, 130.0)), Some(AgentKind::Bicycle));
    let motos = sp.rng.random_range(0..3usize);
    sp.place_vehicles_of(motos, Some((ego, 130.0)), Some(AgentKind::Motorcycle));
    let mut avoid = Vec::new();
    if sp.rng.random_bool(0.6)
        && let Some(zone) = sp.place_roadwork(ego)
    {
        avoid.push(zone);
    }
    let occupancy = sp.rng.random_range(0.25..0.75);
    sp.place_parked(occupancy, &avoid);
    let per_km = sp.rng.random_range(12.0..30.0);
    sp.place_walkers(per_km);
    let standing = sp.rng.random_range(4..14usize);
    let barriers = if sp.rng.random_bool(0.35) {
        sp.rng.random_range(1..4usize)
    } else {
        0
    };
    sp.place_standing(standing, barriers, ego);
    Some(sp.setup)
}

/// Agents (ids) that touch the ego, or moving vehicles that touch other agents, while sensors
/// record (scene time −0.1 … last keyframe + 0.1 s).
pub fn overlapping_agents(sim: &SimOutput, frames: usize) -> BTreeSet<usize> {
    let mut bad = BTreeSet::new();
    let t_last = (frames - 1) as f64 * KEYFRAME_S;
    let i0 = (((-0.1) - sim.t_begin) / SIM_DT).floor().max(0.0) as usize;
    let i1 = (((t_last + 0.1) - sim.t_begin) / SIM_DT).ceil() as usize;
    for i in i0..=i1.min(sim.ego.len() - 1) {
        let t = sim.t_begin + i as f64 * SIM_DT;
        let ego = ego_obb(&sim.ego[i]);
        let near: Vec<(usize, super::obb::Obb, bool, bool)> = sim
            .agents
            .iter()
            .filter_map(|a| {
                let o = a.obb_at(sim.t_begin, t);
                let d = (o.center.truncate() - ego.center.truncate()).length();
                (d < 90.0).then_some((a.spec.id, o, !a.is_static(), a.spec.kind.is_pedestrian()))
            })
            .collect();
        for (id, o, _, _) in &near {
            let reach = ego.half.truncate().length() + o.half.truncate().length() + 0.3;
            if (o.center - ego.center).truncate().length() < reach && ego.footprints_overlap(o, 0.1)
            {
                bad.insert(*id);
            }
        }
        if i % 2 == 0 {
            for a in 0..near.len() {
                for b in a + 1..near.len() {
                    let (ia, oa, ma, pa) = &near[a];
                    let (ib, ob, mb, pb) = &near[b];
                    if !(*ma || *mb) || (*pa && *pb) {
                        continue;
                    }
                    let reach = oa.half.truncate().length() + ob.half.truncate().length();
                    if (oa.center - ob.center).truncate().length() < reach
                        && oa.footprints_overlap(ob, 0.0)
                    {
                        // Drop the moving one (pedestrians before vehicles).
                        let drop = match (*ma, *mb) {
                            (true, false) => *ia,
                            (false, true) => *ib,
                            _ if *pa => *ia,
                            _ if *pb => *ib,
                            _ => (*ia).max(*ib),
                        };
                        bad.insert(drop);
                    }
                }
            }
        }
    }
    bad
}

/// Share of left/right keyframes of a simulated scene whose first keyframe is at simulation
/// scene time `shift` (scenes too short for a 3 s future count the offset over what they have).
fn turn_share(sim: &SimOutput, frames: usize, shift: f64) -> f64 {
    let n = frames.saturating_sub(COMMAND_STEPS);
    let t = |k: usize| shift + k as f64 * KEYFRAME_S;
    if n == 0 {
        let steps = (frames - 1).min(COMMAND_STEPS);
        return if lateral_between(sim, t(0), t(steps)).abs() >= Command::LATERAL_THRESHOLD_M {
            1.0
        } else {
            0.0
        };
    }
    let turning = (0..n)
        .filter(|&k| {
            Command::from_lateral(lateral_between(sim, t(k), t(k + COMMAND_STEPS)))
                != Command::Straight
        })
        .count();
    turning as f64 / n as f64
}

/// The scene-time shift (s, a multiple of the keyframe period) that puts the most turning
/// keyframes inside the scene; the earliest among equals.
fn best_shift(sim: &SimOutput, frames: usize) -> f64 {
    let mut best = (0.0, f64::NEG_INFINITY);
    let steps = (MAX_SHIFT_S / KEYFRAME_S).round() as usize;
    for k in 0..=steps {
        let shift = k as f64 * KEYFRAME_S;
        let share = turn_share(sim, frames, shift);
        if share > best.1 + 1e-12 {
            best = (shift, share);
        }
    }
    best.0
}

/// Simulates `setup` with the scene starting `shift` seconds later than planned, removing agents
/// that would touch the ego (re-simulating without them).
fn simulate_clean(
    town: &Town,
    setup: &SceneSetup,
    frames: usize,
    shift: f64,
) -> (SimOutput, usize) {
    let run = |excluded: &BTreeSet<usize>| {
        let mut out = simulate(town, setup, excluded);
        out.t_begin -= shift;
        out
    };
    let mut excluded = BTreeSet::new();
    for _ in 0..4 {
        let out = run(&excluded);
        let bad = overlapping_agents(&out, frames);
        if bad.is_empty() {
            return (out, excluded.len());
        }
        excluded.extend(bad);
    }
    let mut out = run(&excluded);
    let bad = overlapping_agents(&out, frames);
    out.agents.retain(|a| !bad.contains(&a.spec.id));
    (out, excluded.len() + bad.len())
}

/// Simulates scene `index` of the dataset. A turn-focused scene is simulated a little longer and
/// its window placed where the ego turns; candidates are drawn until one turns enough (at most
/// 8 draws; the best is kept).
///
/// # Errors
/// [`SynthError::Scene`] when no candidate could be drawn at all.
pub fn build_scene(
    town: &Town,
    seed: u64,
    index: usize,
    name: &str,
    frames: usize,
    turn_focused: bool,
) -> Result<Scene, SynthError> {
    let mut best: Option<(f64, Scene)> = None;
    let max_attempts = if turn_focused { 8 } else { 1 };
    for attempt in 0..max_attempts {
        let Some(setup) = draw(town, seed, index, attempt, frames, turn_focused) else {
            continue;
        };
        let shift = if turn_focused {
            best_shift(&simulate(town, &setup, &BTreeSet::new()), frames)
        } else {
            0.0
        };
        let (sim, removed) = simulate_clean(town, &setup, frames, shift);
        let share = turn_share(&sim, frames, 0.0);
        let moving = sim.ego.iter().any(|e| e.v > 1.0);
        let score = share + if moving { 0.0 } else { -1.0 };
        let scene = Scene {
            sim,
            removed,
            attempts: attempt + 1,
            turn_focused,
        };
        let accept = !turn_focused || share >= 0.3;
        if best.as_ref().is_none_or(|(b, _)| score > *b) {
            best = Some((score, scene));
        }
        if accept && moving {
            break;
        }
    }
    best.map(|(_, s)| s).ok_or_else(|| SynthError::Scene {
        scene: name.to_string(),
        message: "no lane to start the ego on".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::{AgentTrack, EGO_SIZE};

    fn scene(index: usize, frames: usize) -> (Town, Scene) {
        let town = Town::build("boston-seaport", 11).expect("town");
        let s = build_scene(&town, 11, index, "scene-test", frames, true).expect("scene");
        (town, s)
    }

    #[test]
    fn ego_never_touches_an_agent() {
        let (_, s) = scene(0, 24);
        assert!(overlapping_agents(&s.sim, 24).is_empty());
        assert_eq!(s.sim.forced_entries, 0);
        // And the boxes are really apart at every keyframe (independent check).
        for k in 0..24 {
            let t = k as f64 * KEYFRAME_S;
            let ego = ego_obb(&s.sim.ego_at(t));
            for a in &s.sim.agents {
                assert!(
                    !ego.footprints_overlap(&a.obb_at(s.sim.t_begin, t), 0.0),
                    "agent {} at {t}",
                    a.spec.id
                );
            }
        }
        let _ = EGO_SIZE;
    }

    #[test]
    fn kinematics_stay_plausible() {
        for index in 0..3 {
            let (_, s) = scene(index, 30);
            let mut max_a: f64 = 0.0;
            let mut max_lat: f64 = 0.0;
            let mut hard = 0usize;
            // The logged window: what the CAN bus and the keyframes cover.
            let logged: Vec<_> = s
                .sim
                .ego
                .iter()
                .enumerate()
                .filter(|(i, _)| s.sim.t_begin + *i as f64 * SIM_DT >= -1.0)
                .map(|(_, e)| *e)
                .collect();
            for e in &logged {
                assert!(e.v >= 0.0 && e.v < 15.0, "ego speed {}", e.v);
                max_a = max_a.max(e.a.abs());
                max_lat = max_lat.max(e.lateral_accel().abs());
                hard += usize::from(e.a.abs() > 3.0);
            }
            assert!(max_a <= 4.0 + 1e-9, "ego |a| {max_a}");
            assert!(
                (hard as f64) < 0.02 * logged.len() as f64,
                "{hard} steps above 3 m/s²"
            );
            assert!(max_lat < 3.2, "ego lateral acceleration {max_lat}");
            for a in s.sim.agents.iter().filter(|a| !a.is_static()) {
                check_agent(a, s.sim.t_begin);
            }
        }
    }

    fn check_agent(a: &AgentTrack, t_begin: f64) {
        let vmax = if a.spec.kind.is_pedestrian() {
            2.0
        } else {
            16.0
        };
        for w in a.states.windows(3) {
            let v = (DVec2::new(w[1].x - w[0].x, w[1].y - w[0].y) / SIM_DT).length();
            let v2 = (DVec2::new(w[2].x - w[1].x, w[2].y - w[1].y) / SIM_DT).length();
            assert!(
                v < vmax,
                "agent {} ({:?}) speed {v}",
                a.spec.id,
                a.spec.kind
            );
            let acc = (v2 - v) / SIM_DT;
            assert!(
                acc.abs() < 8.5,
                "agent {} ({:?}) acceleration {acc}",
                a.spec.id,
                a.spec.kind
            );
        }
        let _ = t_begin;
    }

    #[test]
    fn raw_simulation_keeps_everyone_apart() {
        // Without the collision-removal safety net: IDM gaps, junction reservations, yielding and
        // the pedestrian rules alone keep every box apart near the ego.
        for (loc, seed) in [
            ("boston-seaport", 9u64),
            ("singapore-onenorth", 9),
            ("singapore-hollandvillage", 21),
        ] {
            let town = Town::build(loc, seed).expect("town");
            for index in 0..4 {
                let setup = draw(&town, seed, index, 0, 40, true).expect("setup");
                let out = simulate(&town, &setup, &BTreeSet::new());
                let bad = overlapping_agents(&out, 40);
                assert!(bad.is_empty(), "{loc} scene {index}: agents {bad:?} touch");
                assert_eq!(out.forced_entries, 0);
            }
        }
    }

    #[test]
    fn turn_focused_scenes_turn() {
        let town = Town::build("singapore-queenstown", 5).expect("town");
        let mut turning = 0;
        let mut total = 0;
        for index in 0..4 {
            let s = build_scene(&town, 5, index, "scene-test", 40, true).expect("scene");
            let c = commands(&s.sim, 40);
            turning += c.iter().filter(|c| **c != Command::Straight).count();
            total += c.len();
        }
        assert!(
            turning as f64 >= 0.2 * total as f64,
            "{turning}/{total} turning keyframes"
        );
    }

    #[test]
    fn scenes_have_stops_and_classes() {
        let (_, s) = scene(1, 40);
        let kinds: BTreeSet<AgentKind> = s.sim.agents.iter().map(|a| a.spec.kind).collect();
        for k in [AgentKind::Car, AgentKind::Adult, AgentKind::Truck] {
            assert!(kinds.contains(&k), "{k:?} missing");
        }
        // Some vehicles stop and start again (queues, lights, crossings).
        let restarts = s
            .sim
            .agents
            .iter()
            .filter(|a| !a.is_static() && !a.spec.kind.is_pedestrian())
            .filter(|a| {
                let stopped = a.states.iter().position(|st| st.v < 0.1);
                stopped.is_some_and(|i| a.states[i..].iter().any(|st| st.v > 2.0))
            })
            .count();
        assert!(restarts > 0, "no vehicle stops and restarts");
    }
}
