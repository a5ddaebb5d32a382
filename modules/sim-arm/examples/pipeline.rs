//! A stand-in for the rest of the stack over real LCM: answers every status of a running
//! `dualarm-sim-arm` with a constant command per arm (0.01 rad/s on joint 2, actuated in every
//! scenario) for a given number of steps, and reports the step rate (lockstep: the status →
//! commands → status round trip; real time: the ticker) and the last left status.
//!
//! ```sh
//! URL='udpm://239.255.76.67:7701?ttl=0'
//! dualarm-sim-arm --config config/sim-arm/thesis-sim.ron --lcm-url "$URL" &
//! cargo run --release -p dualarm-sim-arm --example pipeline -- "$URL" 50000
//! kill %1
//! ```

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::{Duration, Instant};

use lcm::Lcm;
use lcmtypes::dualarm::{ArmCommand, ArmStatus};

const ARMS: [(&str, &str, &str); 2] = [
    ("left_arm", "LEFT_ARM_STATUS", "LEFT_ARM_COMMAND"),
    ("right_arm", "RIGHT_ARM_STATUS", "RIGHT_ARM_COMMAND"),
];

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let url = args
        .next()
        .unwrap_or_else(|| "udpm://239.255.76.67:7701?ttl=0".into());
    let steps: i64 = args.next().map_or(Ok(50_000), |s| s.parse())?;
    let lcm = Lcm::new(Some(&url))?;
    let inbox: Rc<RefCell<VecDeque<(usize, ArmStatus)>>> = Rc::default();
    let mut subs = Vec::new();
    for (i, (_, status, _)) in ARMS.iter().enumerate() {
        let inbox = inbox.clone();
        let sub = lcm.subscribe(status, move |_: &str, s: ArmStatus| {
            inbox.borrow_mut().push_back((i, s))
        })?;
        sub.set_queue_capacity(0)?;
        subs.push(sub);
    }
    let velocity = vec![0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut commands: Vec<ArmCommand> = ARMS
        .iter()
        .map(|(arm, _, _)| ArmCommand {
            arm_name: arm.to_string(),
            num_joints: 7,
            velocity: velocity.clone(),
            ..Default::default()
        })
        .collect();
    // (seq, retries) of the latest status each arm has shown: a re-published status (a
    // sim-arm retry) is answered again, as the stack's modules do.
    let mut seen = [(-1i64, 0i32); 2];
    let mut answered = (-1i64, 0i32);
    let mut first: Option<(Instant, i64)> = None;
    let mut retries = 0;
    let mut last: Option<ArmStatus> = None;
    let deadline = Instant::now() + Duration::from_secs(600);
    while Instant::now() < deadline {
        lcm.handle_timeout(Duration::from_secs(1))?;
        let pending: Vec<(usize, ArmStatus)> = inbox.borrow_mut().drain(..).collect();
        for (i, s) in pending {
            retries += i64::from(s.flags & ArmStatus::FLAG_RETRY != 0 && s.seq > 0);
            seen[i] = seen[i].max((s.seq, s.retries));
            if i == 0 {
                last = Some(s);
            }
        }
        let k = seen[0].min(seen[1]);
        if k > answered && k.0 >= 0 {
            if first.is_none() {
                first = Some((Instant::now(), k.0));
            }
            if let Some((t0, k0)) = first
                && k.0 - k0 >= steps
            {
                let elapsed = t0.elapsed().as_secs_f64();
                let n = (k.0 - k0) as f64;
                println!(
                    "{} steps over {url} in {elapsed:.3} s: {:.0} steps/s, {:.1} µs per \
                     step; {retries} retries seen",
                    k.0 - k0,
                    n / elapsed,
                    elapsed / n * 1e6
                );
                if let Some(s) = last {
                    println!(
                        "left arm at seq {}: q2 = {:.6} rad, flags {:#x}, overruns {}",
                        s.seq, s.position[1], s.flags, s.overruns
                    );
                }
                return Ok(());
            }
            for (c, (_, _, channel)) in commands.iter_mut().zip(ARMS) {
                c.arm_seq = k.0;
                c.seq = k.0;
                lcm.publish(channel, c)?;
            }
            answered = k;
        }
    }
    anyhow::bail!("no progress within the deadline (is dualarm-sim-arm running on {url}?)")
}
