//! Two "hosts" on one machine for the tests across hosts: two network namespaces joined by a
//! veth pair, each with the multicast route on its veth end and loopback multicast off, so that
//! nothing passes between them except over the veth (as between two computers on one
//! network). [`TwoHosts::partition`] drops the traffic between them with the link up (an
//! nftables rule in each namespace: the other side's source address dropped at prerouting;
//! taking the veth down would also remove each side's own multicast route). Needs root (or
//! CAP_NET_ADMIN) and `ip`; the partition needs `nft`. Every [`TwoHosts`] creates its own
//! namespaces and removes them when dropped.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use crate::run::Running;

/// The launch URL of `launch/two-host.ron` (its own namespaces: no other test shares it).
pub const TWO_HOST_URL: &str = "udpm://239.255.76.67:7667?ttl=1";

/// One side: its namespace and address.
#[derive(Debug, Clone)]
pub struct Host {
    pub name: &'static str,
    pub netns: String,
    pub address: &'static str,
}

/// Two namespaces `robot` and `station` joined by a veth pair.
#[derive(Debug)]
pub struct TwoHosts {
    pub robot: Host,
    pub station: Host,
    partitioned: bool,
}

fn ip(args: &[&str]) -> Result<(), String> {
    run("ip", args)
}

fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(program)
        .args(args)
        .output()
        .map_err(|e| format!("`{program}` cannot run: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl TwoHosts {
    /// Sets up both namespaces; `Err` says why they cannot be made here (not root, no `ip`, a
    /// kernel without network namespaces): the test is then skipped with that message.
    pub fn new() -> Result<TwoHosts, String> {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let prefix = format!(
            "da{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let hosts = TwoHosts {
            robot: Host {
                name: "robot",
                netns: format!("{prefix}-robot"),
                address: "10.200.0.1",
            },
            station: Host {
                name: "station",
                netns: format!("{prefix}-station"),
                address: "10.200.0.2",
            },
            partitioned: false,
        };
        // Dropped on any error below: whatever was made is removed.
        ip(&["netns", "add", &hosts.robot.netns])?;
        ip(&["netns", "add", &hosts.station.netns])?;
        ip(&[
            "-n",
            &hosts.robot.netns,
            "link",
            "add",
            "veth0",
            "type",
            "veth",
            "peer",
            "name",
            "veth0",
            "netns",
            &hosts.station.netns,
        ])?;
        for h in [&hosts.robot, &hosts.station] {
            let ns = h.netns.as_str();
            ip(&[
                "-n",
                ns,
                "addr",
                "add",
                &format!("{}/30", h.address),
                "dev",
                "veth0",
            ])?;
            ip(&["-n", ns, "link", "set", "veth0", "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "multicast", "off"])?;
            ip(&["-n", ns, "route", "add", "224.0.0.0/4", "dev", "veth0"])?;
        }
        Ok(hosts)
    }

    /// The side named `robot` or `station`.
    pub fn host(&self, name: &str) -> &Host {
        match name {
            "robot" => &self.robot,
            "station" => &self.station,
            other => panic!("no host {other}"),
        }
    }

    /// `dualarm ARGS` inside `host`'s namespace, in `dir` (see [`Running::spawn_in`]).
    pub fn dualarm(&self, host: &str, dir: &Path, args: &[&str]) -> Running {
        let ns = self.host(host).netns.clone();
        Running::spawn_wrapped(dir, &["ip", "netns", "exec", &ns], args)
    }

    /// Whether `nft` is here (the partition needs it).
    pub fn can_partition() -> Result<(), String> {
        run("nft", &["--version"]).map_err(|e| format!("{e} (install nftables)"))
    }

    /// Drops every packet from the other side in both namespaces (the link stays up).
    pub fn partition(&mut self) -> Result<(), String> {
        for (me, other) in [(&self.robot, &self.station), (&self.station, &self.robot)] {
            let ns = me.netns.as_str();
            let nft = |rule: &str| run("ip", &["netns", "exec", ns, "nft", rule]);
            nft("add table inet partition")?;
            nft(
                "add chain inet partition in { type filter hook prerouting priority -300; policy \
                 accept; }",
            )?;
            nft(&format!(
                "add rule inet partition in ip saddr {} drop",
                other.address
            ))?;
        }
        self.partitioned = true;
        Ok(())
    }

    /// Lets the traffic through again.
    pub fn heal(&mut self) -> Result<(), String> {
        for h in [&self.robot, &self.station] {
            run(
                "ip",
                &[
                    "netns",
                    "exec",
                    &h.netns,
                    "nft",
                    "delete table inet partition",
                ],
            )?;
        }
        self.partitioned = false;
        Ok(())
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace removes its veth end, and with it the peer.
        for h in [&self.robot, &self.station] {
            let _ = ip(&["netns", "del", &h.netns]);
        }
    }
}
