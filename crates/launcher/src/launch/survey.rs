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

/// Listens on every URL for `window`; what was heard.
pub fn survey(urls: &[&str], window: Duration) -> anyhow::Result<BusSurvey> {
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
    loop {
        let now = Instant::now();
        if now >= deadline {
            break;
        }
        let mut fds: Vec<libc::pollfd> = instances
            .iter()
            .map(|(lcm, _)| libc::pollfd {
                fd: lcm.fileno(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        let ms = (deadline - now).as_millis().clamp(1, i32::MAX as u128) as i32;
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
