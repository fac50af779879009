//! `--sink ros2:TOPIC` (§17, the `ros2` feature): live publishes sensor_msgs/JointState that a
//! ROS 2 subscriber (here ros2-client's, over DDS on this machine) receives. Runs with
//! `cargo test --release --features ros2 --test ros2_sink` (.ci/run does).
#![cfg(feature = "ros2")]

mod common;

use std::time::{Duration, Instant};

use common::{fixture, walk_results, WALK};
use mocap_retarget::live::ros2::JointState;
use mocap_retarget::live::{LiveOptions, Mapping, SinkSpec, SourceSpec};
use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions};

#[test]
fn live_publishes_joint_states_a_ros2_node_receives() {
    let dir = walk_results("plain", &[]);
    let mapping = Mapping::load(&dir).unwrap();
    let topic = format!("mocap_retarget_test_{}", std::process::id());
    let context = Context::new().unwrap();
    let mut node = context
        .new_node(NodeName::new("/", "listener").unwrap(), NodeOptions::new())
        .unwrap();
    let t = node
        .create_topic(
            &Name::new("/", &topic).unwrap(),
            MessageTypeName::new("sensor_msgs", "JointState"),
            &ros2_client::DEFAULT_SUBSCRIPTION_QOS,
        )
        .unwrap();
    let sub = node.create_subscription::<JointState>(&t, None).unwrap();
    let opts = LiveOptions {
        source: SourceSpec::Replay {
            file: fixture(WALK),
            speed: 4.0,
        },
        sinks: vec![SinkSpec::Ros2 {
            topic: format!("/{topic}"),
        }],
        rate_hz: 250.0,
        margin: 1.0,
        lookahead: 0.1,
        gain: 300.0,
        progress: false,
        duration_s: Some(4.0),
    };
    let m2 = mapping.clone();
    let live = std::thread::spawn(move || mocap_retarget::live::run(&m2, &opts).unwrap());
    let (mut got, start) = (Vec::new(), Instant::now());
    while start.elapsed() < Duration::from_secs(10) && !(live.is_finished() && got.len() > 10) {
        match sub.take() {
            Ok(Some((msg, _))) => got.push(msg),
            _ => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    let report = live.join().unwrap();
    assert!(report.sinks[0].starts_with("ros2:/"), "{:?}", report.sinks);
    assert!(
        got.len() > 100,
        "received {} of {} JointStates",
        got.len(),
        report.cycles
    );
    let names = mapping.robot.joint_names();
    for msg in &got {
        assert_eq!(msg.name, names);
        assert_eq!(msg.position.len(), 6);
        for (q, j) in msg.position.iter().zip(&mapping.robot.joints) {
            assert!(*q >= j.lo && *q <= j.hi, "{q} outside [{}, {}]", j.lo, j.hi);
        }
        assert!(msg.header.stamp.sec > 1_700_000_000);
    }
}
