//! One bus, one stack (docs/architecture.md#one-bus-one-stack): before a launch starts
//! anything it listens on its URL and every routed URL for LAUNCH_STATUS and MODULE_STATUS
//! ([`SURVEY_WINDOW`]: long enough to hear a 1 Hz status), into a [`BusSurvey`].

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use lcm::Lcm;
use lcmtypes::dualarm::{LaunchStatus, ModuleStatus};
use module_kit::channels;

use crate::stack::BusSurvey;

/// A launcher and every module publish their status at 1 Hz: 1.2 s hears each at least once.
pub const SURVEY_WINDOW: Duration = Duration::from_millis(1200);

/// How often a launcher across hosts repeats its claim while it listens.
pub const CLAIM_PERIOD: Duration = Duration::from_millis(200);

/// Listens on every URL for `window`; what was heard. With `claim` (a launcher across hosts,
/// [`crate::stack::join_across_hosts`]) it also publishes that LAUNCH_STATUS on the first URL
/// every [`CLAIM_PERIOD`], so that a launcher of another host listening at the same time
/// hears it.
pub fn survey(
    urls: &[&str],
    window: Duration,
    claim: Option<&LaunchStatus>,
) -> anyhow::Result<BusSurvey> {
    let heard = Rc::new(RefCell::new(BusSurvey::default()));
    let mut instances = Vec::new();
    for &url in urls {
        let lcm = Lcm::new(Some(url)).with_context(|| format!("LCM on {url}"))?;
        let (h, u) = (heard.clone(), url.to_string());
        let launch = lcm.subscribe(channels::LAUNCH_STATUS, move |_: &str, l: LaunchStatus| {
            h.borrow_mut().launch_status(&u, l)
        })?;
        let (h, u) = (heard.clone(), url.to_string());
        let module = lcm.subscribe(channels::MODULE_STATUS, move |_: &str, m: ModuleStatus| {
            h.borrow_mut().module_status(&u, m)
        })?;
        instances.push((lcm, [launch, module]));
    }
    let deadline = Instant::now() + window;
    let mut next_claim = Instant::now();
    loop {
        let mut now = Instant::now();
        if now >= deadline {
            break;
        }
        if let (Some(c), Some((lcm, _))) = (claim, instances.first())
            && now >= next_claim
        {
            let mut c = c.clone();
            c.utime = module_kit::wall_utime();
            lcm.publish(channels::LAUNCH_STATUS, &c)
                .context("publishing the launcher's claim (LAUNCH_STATUS)")?;
            next_claim = now + CLAIM_PERIOD;
            now = Instant::now();
        }
        let until = if claim.is_some() {
            deadline.min(next_claim)
        } else {
            deadline
        };
        let mut fds: Vec<libc::pollfd> = instances
            .iter()
            .map(|(lcm, _)| libc::pollfd {
                fd: lcm.fileno(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        let ms = until
            .saturating_duration_since(now)
            .as_millis()
            .clamp(1, i32::MAX as u128) as i32;
        // SAFETY: `fds` is a live array of `fds.len()` pollfd structs.
        let rc = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ms) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e).context("polling the bus");
        }
        for (fd, (lcm, _)) in fds.iter().zip(&instances) {
            if fd.revents != 0 {
                lcm.drain()?;
            }
        }
    }
    drop(instances);
    Ok(Rc::try_unwrap(heard)
        .map(RefCell::into_inner)
        .unwrap_or_else(|rc| rc.borrow().clone()))
}
