//! The CAN bus expansion of a scene (`can_bus/scene-NNNN_<message>.json`), derived from the
//! simulated ego: pose (50 Hz), IMU (100 Hz), steering feedback (100 Hz), vehicle monitor (2 Hz),
//! Zoe sensors (800 Hz), Zoe vehicle info (100 Hz), the `meta` statistics and the baseline route.
//! Keys are written in sorted order (VAD's 18-d `can_bus` vector depends on the pose key order).

use momad_dataloader::portable_math::PortableMath;
use serde_json::{Map, Value, json};

use super::track::{EgoState, SimOutput};
use momad_dataloader::geometry::wxyz_from_yaw;

/// Steering-wheel to road-wheel ratio of the Zoe.
pub const STEERING_RATIO: f64 = 15.0;
/// Wheel radius (m).
const WHEEL_RADIUS: f64 = 0.31;
/// Track width (m).
const TRACK: f64 = 1.51;

/// A float rounded to 1e-6 (keeps the files small; far below sensor noise).
fn r6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

fn r6a<const N: usize>(v: [f64; N]) -> [f64; N] {
    v.map(r6)
}

/// The message files of one scene: `(file name, JSON bytes)`.
///
/// `t0_us` is the time of the first keyframe, `t_start`/`t_end` the covered scene-time interval (s).
pub fn scene_files(
    scene: &str,
    sim: &SimOutput,
    t0_us: i64,
    t_start: f64,
    t_end: f64,
) -> Result<Vec<(String, Vec<u8>)>, serde_json::Error> {
    let times = |hz: f64| -> Vec<(i64, EgoState)> {
        let step = (1e6 / hz).round() as i64;
        let (u0, u1) = (
            t0_us + (t_start * 1e6).round() as i64,
            t0_us + (t_end * 1e6).round() as i64,
        );
        (0..)
            .map(|k| u0 + k * step)
            .take_while(|&u| u <= u1)
            .map(|u| (u, sim.ego_at((u - t0_us) as f64 * 1e-6)))
            .collect()
    };
    let accel = |e: &EgoState| r6a([e.a, e.lateral_accel(), 9.81]);
    let quat = |e: &EgoState| r6a(wxyz_from_yaw(e.yaw));
    let mut messages: Vec<(&str, Vec<Value>)> = Vec::new();
    messages.push((
        "ms_imu",
        times(100.0)
            .iter()
            .map(|(u, e)| json!({"linear_accel": accel(e), "q": quat(e), "rotation_rate": r6a([0.0, 0.0, e.yaw_rate()]), "utime": u}))
            .collect(),
    ));
    messages.push((
        "pose",
        times(50.0)
            .iter()
            .map(|(u, e)| {
                json!({"accel": accel(e), "orientation": quat(e), "pos": r6a([e.x, e.y, 0.0]), "rotation_rate": r6a([0.0, 0.0, e.yaw_rate()]), "utime": u, "vel": r6a([e.v, 0.0, 0.0])})
            })
            .collect(),
    ));
    messages.push((
        "steeranglefeedback",
        times(100.0)
            .iter()
            .map(|(u, e)| json!({"utime": u, "value": r6(e.steer * STEERING_RATIO)}))
            .collect(),
    ));
    let vm = times(2.0)
        .iter()
        .map(|(u, e)| vehicle_monitor(*u, e))
        .collect();
    messages.push(("vehicle_monitor", vm));
    let info = times(100.0)
        .iter()
        .map(|(u, e)| zoe_veh_info(*u, e))
        .collect();
    messages.push(("zoe_veh_info", info));
    messages.push((
        "zoesensors",
        times(800.0)
            .iter()
            .map(|(u, e)| {
                json!({"brake_sensor": r6(0.17 + (-e.a).max(0.0) * 0.08), "steering_sensor": r6(0.5 + e.steer / (2.0 * super::ego::MAX_STEER)), "throttle_sensor": r6(0.15 + e.a.max(0.0) * 0.1), "utime": u})
            })
            .collect(),
    ));
    let meta = meta_of(&messages);
    let route = baseline_route(sim, t_start, t_end);
    let mut files = Vec::new();
    for (name, rows) in messages {
        files.push((
            format!("{scene}_{name}.json"),
            serde_json::to_vec(&Value::Array(rows))?,
        ));
    }
    files.push((
        format!("{scene}_meta.json"),
        serde_json::to_vec(&Value::Object(meta))?,
    ));
    files.push((
        format!("{scene}_route.json"),
        serde_json::to_vec(&Value::Array(route))?,
    ));
    files.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(files)
}

/// Wheel revolutions per minute at speed `v` (m/s).
fn rpm(v: f64) -> f64 {
    v / (std::f64::consts::TAU * WHEEL_RADIUS) * 60.0
}

/// One `vehicle_monitor` message (2 Hz) at `u` µs.
fn vehicle_monitor(u: i64, e: &EgoState) -> Value {
    let braking = e.a < -0.3;
    let (l, r) = (
        rpm(e.v * (1.0 - e.kappa * TRACK / 2.0)),
        rpm(e.v * (1.0 + e.kappa * TRACK / 2.0)),
    );
    let mut m = Map::new();
    m.insert(
        "available_distance".into(),
        json!((120.0 - e.odometer / 1000.0).round() as i64),
    );
    m.insert("battery_level".into(), json!(80));
    m.insert(
        "brake".into(),
        json!(if braking {
            (-e.a * 20.0).round() as i64
        } else {
            0
        }),
    );
    m.insert("brake_switch".into(), json!(if braking { 2 } else { 1 }));
    m.insert("gear_position".into(), json!(7));
    m.insert("left_signal".into(), json!(i64::from(e.indicator > 0)));
    m.insert("rear_left_rpm".into(), json!(r6(l)));
    m.insert("rear_right_rpm".into(), json!(r6(r)));
    m.insert("right_signal".into(), json!(i64::from(e.indicator < 0)));
    m.insert(
        "steering".into(),
        json!(r6((e.steer * STEERING_RATIO).to_degrees())),
    );
    m.insert("steering_speed".into(), json!(0));
    m.insert(
        "throttle".into(),
        json!(if e.a > 0.05 {
            (e.a * 200.0).round() as i64
        } else {
            0
        }),
    );
    m.insert("utime".into(), json!(u));
    m.insert("vehicle_speed".into(), json!(r6(e.v * 3.6)));
    m.insert("yaw_rate".into(), json!(r6(e.yaw_rate().to_degrees())));
    Value::Object(m)
}

/// One `zoe_veh_info` message (100 Hz) at `u` µs.
fn zoe_veh_info(u: i64, e: &EgoState) -> Value {
    let (l, r) = (
        rpm(e.v * (1.0 - e.kappa * TRACK / 2.0)),
        rpm(e.v * (1.0 + e.kappa * TRACK / 2.0)),
    );
    let front = rpm(e.v * (1.0 + (e.steer.ptan()).powi(2)).sqrt());
    let mut m = Map::new();
    m.insert(
        "FL_wheel_speed".into(),
        json!(r6(front * (l / rpm(e.v).max(1e-9)).min(2.0))),
    );
    m.insert(
        "FR_wheel_speed".into(),
        json!(r6(front * (r / rpm(e.v).max(1e-9)).min(2.0))),
    );
    m.insert("RL_wheel_speed".into(), json!(r6(l)));
    m.insert("RR_wheel_speed".into(), json!(r6(r)));
    m.insert("left_solar".into(), json!(0));
    m.insert("longitudinal_accel".into(), json!(r6(e.a)));
    m.insert("meanEffTorque".into(), json!(r6(e.a.max(0.0) * 60.0)));
    m.insert("odom".into(), json!(r6(e.odometer)));
    m.insert("odom_speed".into(), json!(r6(e.v * 3.6)));
    m.insert(
        "pedal_cc".into(),
        json!(if e.a > 0.05 {
            (e.a * 200.0).round() as i64
        } else {
            0
        }),
    );
    m.insert(
        "regen".into(),
        json!(if e.a < -0.3 {
            (-e.a * 10.0).round() as i64
        } else {
            0
        }),
    );
    m.insert("requestedTorqueAfterProc".into(), json!(r6(e.a * 60.0)));
    m.insert("right_solar".into(), json!(0));
    m.insert(
        "steer_corrected".into(),
        json!(r6((e.steer * STEERING_RATIO).to_degrees())),
    );
    m.insert("steer_offset_can".into(), json!(-12.6));
    m.insert(
        "steer_raw".into(),
        json!(r6((e.steer * STEERING_RATIO).to_degrees() + 12.6)),
    );
    m.insert("transversal_accel".into(), json!(r6(e.lateral_accel())));
    m.insert("utime".into(), json!(u));
    Value::Object(m)
}

/// `<scene>_meta.json`: count, frequency and time span of every message type.
fn meta_of(messages: &[(&str, Vec<Value>)]) -> Map<String, Value> {
    let mut meta = Map::new();
    for (name, rows) in messages {
        let first = rows.first().and_then(|r| r["utime"].as_i64()).unwrap_or(0);
        let last = rows.last().and_then(|r| r["utime"].as_i64()).unwrap_or(0);
        let span = (last - first) as f64 * 1e-6;
        meta.insert(
            (*name).to_string(),
            json!({"message_count": rows.len(), "message_freq": if span > 0.0 { rows.len() as f64 / span } else { 0.0 }, "timespan": span, "var_stats": {}}),
        );
    }
    meta
}

/// The baseline route: the planned path from 10 m before the covered interval to 50 m after it.
fn baseline_route(sim: &SimOutput, t_start: f64, t_end: f64) -> Vec<Value> {
    let s0 = sim.ego_at(t_start).route_s - 10.0;
    let s1 = sim.ego_at(t_end).route_s + 50.0;
    sim.ego_route
        .iter()
        .enumerate()
        .filter(|(i, _)| (*i as f64) >= s0 && (*i as f64) <= s1)
        .map(|(_, p)| json!([r6(p[0]), r6(p[1])]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::build_scene;
    use crate::town::Town;
    use crate::track::EGO_WHEELBASE;

    #[test]
    fn messages_follow_the_ego() {
        let town = Town::build("boston-seaport", 4).expect("town");
        let s = build_scene(&town, 4, 0, "scene-0001", 12, true).expect("scene");
        let files =
            scene_files("scene-0001", &s.sim, 1_533_000_000_000_000, -1.0, 6.5).expect("json");
        assert_eq!(files.len(), 8);
        let get = |name: &str| -> Value {
            let (_, b) = files
                .iter()
                .find(|(f, _)| f == &format!("scene-0001_{name}.json"))
                .expect("file");
            serde_json::from_slice(b).expect("parse")
        };
        let pose = get("pose");
        let rows = pose.as_array().expect("list");
        assert!(
            (rows.len() as i64 - 376).abs() <= 1,
            "{} pose messages",
            rows.len()
        );
        let keys: Vec<&String> = rows[0].as_object().expect("obj").keys().collect();
        let mut sorted = keys.clone();
        sorted.sort();
        assert_eq!(keys, sorted);
        // The pose at the first keyframe is the ego's.
        let at0 = rows
            .iter()
            .find(|r| r["utime"] == 1_533_000_000_000_000i64)
            .expect("t0");
        let e = s.sim.ego_at(0.0);
        assert!((at0["pos"][0].as_f64().unwrap_or(0.0) - e.x).abs() < 1e-6);
        assert!((at0["vel"][0].as_f64().unwrap_or(-1.0) - e.v).abs() < 1e-6);
        // Steering consistent with curvature: kappa = tan(steer) / L.
        let steer = get("steeranglefeedback");
        let v = steer.as_array().expect("list")[100]["value"]
            .as_f64()
            .unwrap_or(0.0);
        let t = (steer[100]["utime"].as_i64().unwrap_or(0) - 1_533_000_000_000_000) as f64 * 1e-6;
        let k = s.sim.ego_at(t).kappa;
        assert!(((v / STEERING_RATIO).ptan() / EGO_WHEELBASE - k).abs() < 1e-3);
        let meta = get("meta");
        assert!(meta["zoesensors"]["message_freq"].as_f64().unwrap_or(0.0) > 790.0);
        assert!(get("route").as_array().is_some_and(|r| r.len() > 50));
    }
}
