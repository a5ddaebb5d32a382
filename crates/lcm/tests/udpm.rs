//! The binding over UDP multicast on loopback (each test on its own port so tests run in
//! parallel). Needs `ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo`.

mod common;

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use common::{Point, unique_udpm_url};
use lcm::Lcm;

fn handle_until(lcm: &Lcm, deadline: Duration, mut done: impl FnMut() -> bool) {
    let end = Instant::now() + deadline;
    while !done() && Instant::now() < end {
        lcm.handle_timeout(Duration::from_millis(20)).unwrap();
    }
}

#[test]
fn messages_cross_between_instances() {
    let url = unique_udpm_url();
    let tx = Lcm::new(Some(&url)).expect("udpm (is loopback multicast enabled?)");
    let rx = Lcm::new(Some(&url)).unwrap();
    let got = Rc::new(RefCell::new(Vec::new()));
    let g = got.clone();
    let _sub = rx
        .subscribe("P", move |_: &str, p: Point| g.borrow_mut().push(p))
        .unwrap();
    for i in 0..5 {
        tx.publish(
            "P",
            &Point {
                x: i as f64,
                y: 0.0,
                z: 0.0,
            },
        )
        .unwrap();
    }
    handle_until(&rx, Duration::from_secs(5), || got.borrow().len() == 5);
    let xs: Vec<f64> = got.borrow().iter().map(|p| p.x).collect();
    assert_eq!(xs, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
}

#[test]
fn a_large_message_is_fragmented_and_reassembled() {
    let url = unique_udpm_url();
    let lcm = Lcm::new(Some(&url)).unwrap();
    let got = Rc::new(RefCell::new(None));
    let g = got.clone();
    let _sub = lcm
        .subscribe_raw("BIG", move |m| *g.borrow_mut() = Some(m.data.to_vec()))
        .unwrap();
    let big: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
    lcm.publish_raw("BIG", &big).unwrap();
    handle_until(&lcm, Duration::from_secs(5), || got.borrow().is_some());
    assert_eq!(got.borrow().as_deref(), Some(&big[..]));
}

#[test]
fn queue_capacity_limits_what_is_kept() {
    let url = unique_udpm_url();
    let lcm = Lcm::new(Some(&url)).unwrap();
    let count = Rc::new(RefCell::new(0));
    let c = count.clone();
    let sub = lcm
        .subscribe_raw("Q", move |_| *c.borrow_mut() += 1)
        .unwrap();
    sub.set_queue_capacity(2).unwrap();
    for _ in 0..20 {
        lcm.publish_raw("Q", b"x").unwrap();
    }
    // Let liblcm's receive thread read every datagram before dispatching any of them.
    std::thread::sleep(Duration::from_millis(300));
    lcm.drain().unwrap();
    handle_until(&lcm, Duration::from_millis(200), || false);
    let n = *count.borrow();
    // liblcm 1.3.1 keeps capacity + 1 and drops the newest beyond that.
    assert!((2..=3).contains(&n), "kept {n} of 20 with capacity 2");
}

#[test]
fn lcm_default_url_is_used_when_no_url_is_given() {
    let url = unique_udpm_url();
    // SAFETY: this test binary's other tests do not read the environment concurrently in a
    // way that matters (they all pass explicit URLs).
    unsafe { std::env::set_var("LCM_DEFAULT_URL", &url) };
    let lcm = Lcm::new(None).unwrap();
    assert_eq!(lcm.url(), url);
}

/// Drains `rx` until `n` messages arrived or 5 s passed.
fn drain_until(rx: &mut lcm::udpm::BatchReceiver, n: usize) -> Vec<(String, Vec<u8>)> {
    let mut got = Vec::new();
    let end = Instant::now() + Duration::from_secs(5);
    while got.len() < n && Instant::now() < end {
        rx.drain(|c, d| got.push((c.to_string(), d.to_vec())))
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    got
}

#[test]
fn the_batch_receiver_reads_what_liblcm_sends_short_and_fragmented() {
    let url = unique_udpm_url();
    let mut rx = lcm::udpm::BatchReceiver::open(&url, 1 << 22).unwrap();
    let tx = Lcm::new(Some(&url)).unwrap();
    // 200 kB: liblcm sends it in fragments (a datagram carries at most 65,499 bytes).
    let big: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
    let mut sent = Vec::new();
    for i in 0..300u32 {
        let (channel, data) = if i % 100 == 50 {
            ("LAUNCH_CONFIG", big.clone())
        } else {
            ("EE_STATE", i.to_be_bytes().repeat(100))
        };
        tx.publish_raw(channel, &data).unwrap();
        sent.push((channel.to_string(), data));
    }
    let got = drain_until(&mut rx, sent.len());
    assert_eq!(got.len(), sent.len(), "{:?}", rx.stats());
    assert!(got == sent, "every message whole and in order");
    let stats = rx.stats();
    assert_eq!(
        (stats.malformed, stats.incomplete, stats.kernel_drops),
        (0, 0, 0)
    );
    assert_eq!(stats.messages, 300);
    assert!(
        stats.datagrams > 300,
        "the large ones came in fragments: {stats:?}"
    );
}

#[test]
fn the_batch_receiver_counts_what_the_kernel_dropped_for_a_full_buffer() {
    let url = format!("{}&recv_buf_size=16384", unique_udpm_url());
    let mut rx = lcm::udpm::BatchReceiver::open(&url, 1 << 22).unwrap();
    assert!(rx.receive_buffer() <= 1 << 16, "the URL's size wins");
    let tx = Lcm::new(Some(&url)).unwrap();
    let published = 2000u64;
    for i in 0..published {
        tx.publish_raw("FLOOD", &i.to_be_bytes().repeat(64))
            .unwrap();
    }
    let mut got = 0;
    rx.drain(|_, _| got += 1).unwrap();
    // The kernel stamps its drop count on the next datagram it queues.
    tx.publish_raw("LAST", b"x").unwrap();
    let end = Instant::now() + Duration::from_secs(5);
    let mut last = false;
    while !last && Instant::now() < end {
        rx.drain(|c, _| {
            got += 1;
            last |= c == "LAST";
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let stats = rx.stats();
    assert!(last, "{stats:?}");
    assert!(
        stats.kernel_drops > 0,
        "a 16 kB buffer overflows: {stats:?}"
    );
    assert_eq!(
        got + stats.kernel_drops,
        published + 1,
        "every message either delivered or counted as dropped: {stats:?}"
    );
}

#[test]
fn the_batch_receiver_refuses_what_is_not_udpm() {
    let e = lcm::udpm::BatchReceiver::open("memq://", 1 << 20)
        .err()
        .unwrap();
    assert!(e.to_string().contains("udpm:// URLs only"), "{e}");
}
