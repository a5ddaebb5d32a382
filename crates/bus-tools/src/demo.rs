//! `dualarm demo`: publishes one message of every stack type over LCM, receives each back
//! through a typed subscription and prints what arrived. A smoke test of the installation
//! (liblcm, loopback multicast, generated types).

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use lcm::{Lcm, Message};
use lcmtypes::dualarm::*;

/// One channel's outcome.
struct Row {
    channel: &'static str,
    type_name: &'static str,
    bytes: usize,
    received: Rc<RefCell<bool>>,
    _sub: lcm::Subscription,
}

fn typed<T: Message + PartialEq + 'static>(
    lcm: &Lcm,
    channel: &'static str,
    msg: T,
) -> anyhow::Result<(Row, Vec<u8>)> {
    let bytes = msg.encode()?;
    let received = Rc::new(RefCell::new(false));
    let r = received.clone();
    let sub = lcm.subscribe(channel, move |_: &str, got: T| {
        if got == msg {
            *r.borrow_mut() = true;
        }
    })?;
    Ok((
        Row {
            channel,
            type_name: T::TYPE_NAME,
            bytes: bytes.len(),
            received,
            _sub: sub,
        },
        bytes,
    ))
}

/// Runs the demo; errors if any message does not come back identical.
pub fn run(url: Option<&str>) -> anyhow::Result<()> {
    let lcm = Lcm::new(url).context("creating the LCM instance")?;
    println!("LCM URL: {}", lcm.url());
    // A stack of the demo's own (nonzero, per process): every identity field goes round too.
    let stack_id = 0x00de_40ff_0000_0000 | i64::from(std::process::id());
    let instance = stack_id.rotate_left(17);
    let host = "demo-host".to_string();
    let arm = EeArmState {
        arm_name: "left_arm".into(),
        arm_instance: instance,
        position: [0.094569, 0.572825, 0.0],
        orientation: [1.0, 0.0, 0.0, 0.0],
        num_joints: 7,
        joint_position: vec![0.0; 7],
        jacobian: std::array::from_fn(|_| vec![0.0; 7]),
        ..Default::default()
    };
    let demo_rows = vec![
        typed(
            &lcm,
            "DEMO_ARM_STATUS",
            ArmStatus {
                stack_id,
                instance,
                arm_name: "left_arm".into(),
                num_joints: 2,
                position: vec![0.1, -0.2],
                velocity: vec![0.0; 2],
                commanded_velocity: vec![0.0; 2],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_ARM_COMMAND",
            ArmCommand {
                stack_id,
                instance,
                arm_name: "left_arm".into(),
                num_joints: 2,
                velocity: vec![0.01, 0.0],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_EE_STATE",
            EeState {
                stack_id,
                instance,
                num_arms: 1,
                arms: vec![arm],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_EE_VELOCITY_COMMAND",
            EeVelocityCommand {
                stack_id,
                instance,
                num_arms: 2,
                velocity: vec![[0.1, 0.0, 0.0], [0.0, -0.1, 0.0]],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_PLANNER_STATUS",
            PlannerStatus {
                stack_id,
                instance,
                num_agents: 2,
                dim: 2,
                goal_distance: vec![0.5, 0.5],
                num_components: 1,
                e: vec![0.0],
                rho: vec![1.0],
                eps: vec![0.0],
                margin: vec![0.2],
                margin_m: vec![0.2],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_RESOLUTION_STATUS",
            ResolutionStatus {
                stack_id,
                instance,
                scale: 1.0,
                num_arms: 1,
                arms: vec![ResolutionArm {
                    arm_name: "left_arm".into(),
                    ..Default::default()
                }],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_MODULE_STATUS",
            ModuleStatus {
                stack_id,
                name: "demo".into(),
                host: host.clone(),
                instance,
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_LAUNCH_STATUS",
            LaunchStatus {
                stack_id,
                launch_name: "demo".into(),
                launch_path: "launch/demo.ron".into(),
                launch_digest: "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
                    .into(),
                host,
                instance,
                num_processes: 1,
                processes: vec![ProcessStatus {
                    name: "p".into(),
                    ..Default::default()
                }],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_LAUNCH_CONFIG",
            LaunchConfig {
                stack_id,
                launch_name: "demo".into(),
                launch_digest: "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
                    .into(),
                num_files: 1,
                files: vec![ConfigFile {
                    path: "a.ron".into(),
                    text: "()".into(),
                }],
                ..Default::default()
            },
        )?,
        typed(
            &lcm,
            "DEMO_STACK_CONTROL",
            StackControl {
                stack_id,
                command_id: instance,
                command: StackControl::COMMAND_HOLD,
                reason: "demo".into(),
                ..Default::default()
            },
        )?,
    ];
    for (row, bytes) in &demo_rows {
        lcm.publish_raw(row.channel, bytes)?;
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline && demo_rows.iter().any(|(r, _)| !*r.received.borrow()) {
        lcm.handle_timeout(Duration::from_millis(50))?;
    }
    println!("{:<26} {:<30} {:>6}  result", "channel", "type", "bytes");
    let mut failed = 0;
    for (row, _) in &demo_rows {
        let ok = *row.received.borrow();
        failed += usize::from(!ok);
        println!(
            "{:<26} {:<30} {:>6}  {}",
            row.channel,
            row.type_name,
            row.bytes,
            if ok {
                "decoded, identical"
            } else {
                "NOT RECEIVED"
            }
        );
    }
    if lcm.decode_errors() > 0 {
        bail!("{} messages failed to decode", lcm.decode_errors());
    }
    if failed > 0 {
        bail!(
            "{failed} message types did not come back (is loopback multicast enabled? see scripts/setup.sh)"
        );
    }
    println!(
        "all {} message types published, received and decoded",
        demo_rows.len()
    );
    Ok(())
}
