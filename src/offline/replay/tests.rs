use super::*;

/// Recorded gas readings raise `harmful_gas` in a replay as the gas
/// task raises it live, at the robot's pose the replay has then.
#[test]
fn recorded_gas_readings_raise_harmful_gas() {
    let mut cfg = Config::default();
    cfg.slam.enabled = false;
    cfg.tracker.raise_after = 1;
    let co = cfg
        .monitors
        .gas
        .species
        .iter()
        .find(|s| s.harmful_ppm.is_some())
        .expect("a species with a harmful threshold in the defaults")
        .clone();
    let ppm = co.harmful_ppm.unwrap_or(0.0) * 2.0;
    let t0 = 1_700_000_000_000_000_000i64;
    let mut r = Replay::new(cfg, t0).expect("replay");
    let mut events = Vec::new();
    let mut out = |_: u64, h: &Hazard| events.push(h.clone());
    r.push(
        &Stamped {
            log_ns: t0,
            input: Input::Pose(Pose::new(3.0, 4.0, 0.0), "sim_truth".into()),
        },
        &mut out,
    );
    for k in 0..5 {
        let reading = crate::feed::protocol::Reading {
            sensor: "gas0".into(),
            species: Some(co.name.clone()),
            ppm: Some(ppm),
            position: None,
            sensor_time_s: None,
        };
        r.push(
            &Stamped {
                log_ns: t0 + (k + 1) * 200_000_000,
                input: Input::Readings(vec![reading]),
            },
            &mut out,
        );
    }
    let gas: Vec<_> = events
        .iter()
        .filter(|h| h.kind == HazardKind::HarmfulGas)
        .collect();
    assert!(!gas.is_empty(), "{events:?}");
    assert_eq!(gas[0].position, Some([3.0, 4.0, 0.0]));
    assert_eq!(gas[0].value.as_ref().map(|v| v.value), Some(ppm));
}
