//! Channel routes: which LCM URL carries which channel.
//!
//! On `udpm://` every datagram of a group:port reaches every socket joined to it, so every
//! process of the stack wakes for every message, subscribed or not. Routes put chosen
//! channels on URLs of their own (another port), so a message wakes only the processes that
//! listen to its channel. No routes (the default) is one URL for everything, as before.
//!
//! Routes come from `DUALARM_LCM_ROUTES` (`CHANNEL=URL;CHANNEL=URL`, exact channel names;
//! `dualarm launch` sets it from the launch file's `lcm_routes`). A [`Bus`] holds one
//! [`Lcm`] per distinct URL: a channel is published on and subscribed to on its route's
//! instance (the default URL when it has none); a pattern subscription (`.*`) is made on
//! every instance.

use std::cell::{Cell, OnceCell};
use std::os::fd::RawFd;
use std::rc::Rc;

use lcm::Lcm;

/// The environment variable that carries the routes to every process of a launch.
pub const ROUTES_ENV: &str = "DUALARM_LCM_ROUTES";

/// A route that cannot be: the channel it names (as written) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct RouteError {
    pub channel: String,
    pub message: String,
}

/// Channel → URL, exact names, in the order given.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Routes {
    routes: Vec<(String, String)>,
}

/// Characters of a channel pattern that make it a regex, not a name.
const PATTERN_CHARS: &[char] = &[
    '.', '*', '+', '?', '(', ')', '[', ']', '{', '}', '|', '^', '$', '\\',
];

/// Whether `channel` is a pattern (subscribed on every instance) rather than one name.
pub fn is_pattern(channel: &str) -> bool {
    channel.contains(PATTERN_CHARS)
}

impl Routes {
    /// Routes from (channel, URL) pairs; a channel given twice, an empty name, a pattern,
    /// a control channel ([`crate::channels::CONTROL`]) or an empty URL is an error.
    pub fn new(pairs: impl IntoIterator<Item = (String, String)>) -> Result<Routes, RouteError> {
        let mut routes: Vec<(String, String)> = Vec::new();
        for (channel, url) in pairs {
            let (channel, url) = (channel.trim().to_string(), url.trim().to_string());
            let refuse = |message: String| {
                Err(RouteError {
                    channel: channel.clone(),
                    message,
                })
            };
            if channel.is_empty() || is_pattern(&channel) || channel.contains([';', '=']) {
                return refuse(format!(
                    "route channel `{channel}` must be one channel name"
                ));
            }
            if crate::channels::CONTROL.contains(&channel.as_str()) {
                return refuse(format!(
                    "`{channel}` stays on the launch URL: the operator commands and `dualarm \
                     status` listen there"
                ));
            }
            if url.is_empty() || url.contains(';') {
                return refuse(format!(
                    "route of `{channel}`: URL `{url}` is empty or has a `;`"
                ));
            }
            if routes.iter().any(|(c, _)| *c == channel) {
                return refuse(format!("channel `{channel}` is routed twice"));
            }
            routes.push((channel, url));
        }
        Ok(Routes { routes })
    }

    /// Parses `CHANNEL=URL;CHANNEL=URL` (empty: no routes).
    pub fn parse(text: &str) -> Result<Routes, String> {
        let pairs = text
            .split(';')
            .filter(|item| !item.trim().is_empty())
            .map(|item| {
                item.split_once('=')
                    .map(|(c, u)| (c.to_string(), u.to_string()))
                    .ok_or_else(|| format!("route `{item}` is not CHANNEL=URL"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Routes::new(pairs).map_err(|e| e.to_string())
    }

    /// The routes of `$DUALARM_LCM_ROUTES` (none when unset).
    pub fn from_env() -> Result<Routes, String> {
        match std::env::var(ROUTES_ENV) {
            Ok(text) => Routes::parse(&text).map_err(|e| format!("{ROUTES_ENV}: {e}")),
            Err(_) => Ok(Routes::default()),
        }
    }

    /// The `CHANNEL=URL;...` form of [`Routes::parse`].
    pub fn to_env(&self) -> String {
        self.routes
            .iter()
            .map(|(c, u)| format!("{c}={u}"))
            .collect::<Vec<_>>()
            .join(";")
    }

    pub fn is_empty(&self) -> bool {
        self.routes.is_empty()
    }

    pub fn url_for(&self, channel: &str) -> Option<&str> {
        self.routes
            .iter()
            .find(|(c, _)| c == channel)
            .map(|(_, u)| u.as_str())
    }

    pub fn pairs(&self) -> &[(String, String)] {
        &self.routes
    }

    /// Distinct URLs, first use order.
    pub fn urls(&self) -> Vec<&str> {
        let mut urls: Vec<&str> = Vec::new();
        for (_, u) in &self.routes {
            if !urls.contains(&u.as_str()) {
                urls.push(u);
            }
        }
        urls
    }

    /// The channels routed to `url`.
    pub fn channels_on(&self, url: &str) -> Vec<&str> {
        self.routes
            .iter()
            .filter(|(_, u)| u == url)
            .map(|(c, _)| c.as_str())
            .collect()
    }
}

/// The default LCM instance plus one per routed URL, each created when a channel on it is
/// first used, so a process joins (and wakes for) only the URLs it publishes or listens on.
pub struct Bus {
    /// `[0]` is the default instance (its URL is `urls[0]`).
    instances: Vec<OnceCell<Rc<Lcm>>>,
    urls: Vec<String>,
    /// Instances with a subscription: the ones to poll and drain.
    subscribed: Vec<Cell<bool>>,
    /// Routed channel → index into `instances`.
    channels: Vec<(String, usize)>,
}

impl Bus {
    /// Everything on one instance (no routes).
    pub fn single(lcm: Rc<Lcm>) -> Bus {
        let url = lcm.url().to_string();
        Bus {
            instances: vec![OnceCell::from(lcm)],
            urls: vec![url],
            subscribed: vec![Cell::new(false)],
            channels: Vec::new(),
        }
    }

    /// `default` plus the routes (a route to the default's own URL shares it).
    pub fn new(default: Rc<Lcm>, routes: &Routes) -> Bus {
        let mut bus = Bus::single(default);
        for (channel, url) in routes.pairs() {
            let index = match bus.urls.iter().position(|u| u == url) {
                Some(i) => i,
                None => {
                    bus.urls.push(url.clone());
                    bus.instances.push(OnceCell::new());
                    bus.subscribed.push(Cell::new(false));
                    bus.urls.len() - 1
                }
            };
            bus.channels.push((channel.clone(), index));
        }
        bus
    }

    /// The default instance (unrouted channels, MODULE_STATUS, STACK_CONTROL).
    pub fn default_instance(&self) -> &Rc<Lcm> {
        self.instances[0]
            .get()
            .expect("the default instance exists from the start")
    }

    fn instance(&self, index: usize) -> Result<&Rc<Lcm>, lcm::Error> {
        if let Some(l) = self.instances[index].get() {
            return Ok(l);
        }
        let l = Rc::new(Lcm::new(Some(&self.urls[index]))?);
        Ok(self.instances[index].get_or_init(|| l))
    }

    fn index_of(&self, channel: &str) -> usize {
        self.channels
            .iter()
            .find(|(c, _)| c == channel)
            .map_or(0, |(_, i)| *i)
    }

    /// The instance that carries `channel` (created on first use).
    pub fn for_channel(&self, channel: &str) -> Result<&Rc<Lcm>, lcm::Error> {
        self.instance(self.index_of(channel))
    }

    /// The instances a subscription to `channel` (a name or a pattern: every URL) goes on;
    /// they are polled from now on.
    pub fn for_subscription(&self, channel: &str) -> Result<Vec<&Rc<Lcm>>, lcm::Error> {
        let indices: Vec<usize> = if is_pattern(channel) {
            (0..self.instances.len()).collect()
        } else {
            vec![self.index_of(channel)]
        };
        indices
            .into_iter()
            .map(|i| {
                self.subscribed[i].set(true);
                self.instance(i)
            })
            .collect()
    }

    /// The instances with subscriptions.
    fn listening(&self) -> impl Iterator<Item = &Rc<Lcm>> {
        self.instances
            .iter()
            .zip(&self.subscribed)
            .filter(|(_, s)| s.get())
            .filter_map(|(l, _)| l.get())
    }

    /// The fds to poll: one per instance with a subscription.
    pub fn fds(&self) -> Vec<RawFd> {
        let mut fds = Vec::new();
        self.extend_fds(&mut fds);
        fds
    }

    /// [`Bus::fds`] into a reused vector (the poll loop's).
    pub fn extend_fds(&self, fds: &mut Vec<RawFd>) {
        fds.extend(self.listening().map(|l| l.fileno()));
    }

    /// Dispatches what is queued on every listening instance, at most `max` per instance.
    pub fn drain_at_most(&self, max: usize) -> Result<usize, lcm::Error> {
        let mut n = 0;
        for l in self.listening() {
            n += l.drain_at_most(max)?;
        }
        Ok(n)
    }

    /// Messages that failed to decode, over every instance.
    pub fn decode_errors(&self) -> u64 {
        self.instances
            .iter()
            .filter_map(|l| l.get())
            .map(|l| l.decode_errors())
            .sum()
    }

    /// Instances created so far (the default one included).
    pub fn open_instances(&self) -> usize {
        self.instances.iter().filter(|l| l.get().is_some()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_parse_and_print_back() {
        let text = "LEFT_ARM_STATUS=udpm://239.255.76.67:7701?ttl=0;EE_STATE=udpm://239.255.76.67:7702?ttl=0&recv_buf_size=100000";
        let r = Routes::parse(text).unwrap();
        assert_eq!(
            r.url_for("EE_STATE"),
            Some("udpm://239.255.76.67:7702?ttl=0&recv_buf_size=100000")
        );
        assert_eq!(r.url_for("PLANNER_STATUS"), None);
        assert_eq!(Routes::parse(&r.to_env()).unwrap(), r);
        assert_eq!(r.urls().len(), 2);
        assert!(Routes::parse("").unwrap().is_empty());
        assert!(Routes::parse(" ; ").unwrap().is_empty());
    }

    #[test]
    fn bad_routes_are_refused() {
        assert!(
            Routes::parse("EE_STATE")
                .unwrap_err()
                .contains("CHANNEL=URL")
        );
        assert!(Routes::parse("EE_STATE=").unwrap_err().contains("empty"));
        for control in crate::channels::CONTROL {
            let e = Routes::new([(control.to_string(), "memq://".to_string())]).unwrap_err();
            assert_eq!(e.channel, control);
            assert!(e.message.contains("stays on the launch URL"), "{e}");
        }
        assert!(
            Routes::parse(".*=memq://")
                .unwrap_err()
                .contains("one channel name")
        );
        assert!(
            Routes::parse("A=memq://;A=memq://")
                .unwrap_err()
                .contains("twice")
        );
    }

    #[test]
    fn a_bus_opens_a_routed_url_only_when_one_of_its_channels_is_used() {
        let default = Rc::new(Lcm::new(Some("memq://")).unwrap());
        let routes = Routes::parse("A=memq://;B=memq://?other").unwrap();
        let bus = Bus::new(default.clone(), &routes);
        // A is routed to the default's own URL: it shares the default instance.
        assert!(Rc::ptr_eq(bus.for_channel("A").unwrap(), &default));
        assert!(Rc::ptr_eq(bus.for_channel("C").unwrap(), &default));
        assert_eq!(bus.open_instances(), 1);
        assert!(bus.fds().is_empty(), "nothing subscribed yet");
        let b = bus.for_channel("B").unwrap().clone();
        assert_eq!(bus.open_instances(), 2);
        assert!(!Rc::ptr_eq(&b, &default));
        assert!(bus.fds().is_empty(), "publishing alone is not listening");
        assert_eq!(bus.for_subscription(".*").unwrap().len(), 2);
        assert_eq!(bus.fds().len(), 2);
        assert!(is_pattern("(LEFT|RIGHT)_ARM_STATUS") && !is_pattern("LEFT_ARM_STATUS"));
    }
}
