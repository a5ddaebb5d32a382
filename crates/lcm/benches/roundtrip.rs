//! Publish → receive round trip through the Rust binding next to a minimal C program doing
//! the same over the same kind of URL (udpm on loopback), with an EE_STATE-sized message
//! (2 arms, 7 joints). Criterion measures the Rust paths; the C reference is compiled with
//! gcc and run at the end, and both are printed in one table. Goal: Rust within 10 % of C.

use std::cell::Cell;
use std::process::Command;
use std::rc::Rc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group};
use lcm::{Lcm, Message};
use lcmtypes::dualarm::{EeArmState, EeState};

fn ee_state() -> EeState {
    let arm = |name: &str| EeArmState {
        arm_name: name.into(),
        num_joints: 7,
        joint_position: vec![0.1; 7],
        jacobian: std::array::from_fn(|_| vec![0.2; 7]),
        ..Default::default()
    };
    EeState {
        num_arms: 2,
        arms: vec![arm("left_arm"), arm("right_arm")],
        ..Default::default()
    }
}

fn url(port_offset: u16) -> String {
    format!(
        "udpm://239.255.76.67:{}?ttl=0",
        27000 + (std::process::id() % 1000) as u16 * 4 + port_offset
    )
}

/// Round trips of `iters` raw publishes through the binding, self-delivered.
fn rust_raw(lcm: &Lcm, got: &Cell<u64>, bytes: &[u8], iters: u64) -> Duration {
    let t0 = Instant::now();
    for _ in 0..iters {
        let want = got.get() + 1;
        lcm.publish_raw("RT", bytes).unwrap();
        while got.get() < want {
            assert!(
                lcm.handle_timeout(Duration::from_secs(1)).unwrap(),
                "lost a message"
            );
        }
    }
    t0.elapsed()
}

fn bench(c: &mut Criterion) {
    let msg = ee_state();
    let bytes = msg.encode().unwrap();

    let lcm = Lcm::new(Some(&url(0))).expect("udpm (loopback multicast enabled?)");
    let got = Rc::new(Cell::new(0u64));
    let g = got.clone();
    let _raw = lcm
        .subscribe_raw("RT", move |_| g.set(g.get() + 1))
        .unwrap();
    c.bench_function("roundtrip/rust_raw_udpm", |b| {
        b.iter_custom(|iters| rust_raw(&lcm, &got, &bytes, iters))
    });

    let typed = Lcm::new(Some(&url(1))).unwrap();
    let tgot = Rc::new(Cell::new(0u64));
    let tg = tgot.clone();
    let _typed = typed
        .subscribe("RT", move |_: &str, _: EeState| tg.set(tg.get() + 1))
        .unwrap();
    c.bench_function("roundtrip/rust_typed_udpm", |b| {
        b.iter_custom(|iters| {
            let t0 = Instant::now();
            for _ in 0..iters {
                let want = tgot.get() + 1;
                typed.publish("RT", &msg).unwrap();
                while tgot.get() < want {
                    assert!(typed.handle_timeout(Duration::from_secs(1)).unwrap());
                }
            }
            t0.elapsed()
        })
    });
}

criterion_group!(benches, bench);

/// Builds and runs the C reference; `None` when gcc/pkg-config are missing.
fn c_reference(size: usize, iters: u32) -> Option<f64> {
    let dir = std::env::temp_dir().join(format!("lcm-rt-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).ok()?;
    let exe = dir.join("roundtrip_c");
    if !exe.exists() {
        let flags = Command::new("pkg-config")
            .args(["--cflags", "--libs", "lcm"])
            .output()
            .ok()?;
        let flags = String::from_utf8(flags.stdout).ok()?;
        let src = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/roundtrip.c");
        let ok = Command::new("gcc")
            .args(["-O2", src, "-o"])
            .arg(&exe)
            .args(flags.split_whitespace())
            .status()
            .ok()?
            .success();
        if !ok {
            return None;
        }
    }
    let out = Command::new(&exe)
        .args([&url(2), &size.to_string(), &iters.to_string()])
        .output()
        .ok()?;
    String::from_utf8(out.stdout).ok()?.trim().parse().ok()
}

fn main() {
    benches();
    let size = ee_state().encoded_size();
    // Same-run comparison: median of 5 alternating measurements each.
    let lcm = Lcm::new(Some(&url(3))).unwrap();
    let got = Rc::new(Cell::new(0u64));
    let g = got.clone();
    let _s = lcm
        .subscribe_raw("RT", move |_| g.set(g.get() + 1))
        .unwrap();
    let bytes = vec![0u8; size];
    let (mut rust, mut c) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        rust.push(rust_raw(&lcm, &got, &bytes, 20_000).as_nanos() as f64 / 20_000.0);
        match c_reference(size, 20_000) {
            Some(ns) => c.push(ns),
            None => {
                eprintln!("C reference unavailable (gcc, pkg-config lcm)");
                return;
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (r, cc) = (median(&mut rust), median(&mut c));
    println!("\nround trip, {size}-byte message, udpm loopback, median of 5 x 20000:");
    println!("  rust binding (raw): {r:>8.0} ns");
    println!("  C (liblcm direct):  {cc:>8.0} ns");
    println!("  rust / C:           {:>8.3}", r / cc);
}
