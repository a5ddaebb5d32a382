//! The test's own listener on a run's URL: the latest LAUNCH_STATUS, MODULE_STATUS of each
//! module and status of each arm, dispatched while the test waits for an event it hears on the
//! bus (never a sleep).

use std::cell::{Ref, RefCell};
use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::{Duration, Instant};

use lcm::{Lcm, Subscription};
use lcmtypes::dualarm::{ArmStatus, LaunchStatus, ModuleStatus};

use crate::run::Running;

/// What the listener has heard so far (the latest of each).
#[derive(Debug, Default)]
pub struct Heard {
    pub launch: Option<LaunchStatus>,
    /// By module name.
    pub modules: BTreeMap<String, ModuleStatus>,
    /// By channel (`LEFT_ARM_STATUS`, ...).
    pub arms: BTreeMap<String, ArmStatus>,
}

impl Heard {
    /// A counter of a module's latest MODULE_STATUS.
    pub fn counter(&self, module: &str, name: &str) -> Option<i64> {
        let m = self.modules.get(module)?;
        m.counter_name
            .iter()
            .position(|n| n == name)
            .map(|i| m.counter_value[i])
    }

    /// The module's latest state (ModuleStatus::STATE_*).
    pub fn state(&self, module: &str) -> Option<i8> {
        self.modules.get(module).map(|m| m.state)
    }
}

/// An LCM instance of the test's on the run's URL.
pub struct Listener {
    lcm: Lcm,
    heard: Rc<RefCell<Heard>>,
    _subs: Vec<Subscription>,
}

impl Listener {
    /// Listens to LAUNCH_STATUS, MODULE_STATUS and the two arms' statuses on `url`.
    pub fn new(url: &str) -> Listener {
        let lcm = Lcm::new(Some(url)).expect("test LCM instance");
        let heard = Rc::new(RefCell::new(Heard::default()));
        let h = heard.clone();
        let launch = lcm
            .subscribe("LAUNCH_STATUS", move |_: &str, s: LaunchStatus| {
                h.borrow_mut().launch = Some(s)
            })
            .unwrap();
        let h = heard.clone();
        let modules = lcm
            .subscribe("MODULE_STATUS", move |_: &str, s: ModuleStatus| {
                h.borrow_mut().modules.insert(s.name.clone(), s);
            })
            .unwrap();
        let h = heard.clone();
        let arms = lcm
            .subscribe("(LEFT|RIGHT)_ARM_STATUS", move |ch: &str, s: ArmStatus| {
                h.borrow_mut().arms.insert(ch.to_string(), s);
            })
            .unwrap();
        for sub in [&launch, &modules, &arms] {
            sub.set_queue_capacity(0).unwrap();
        }
        Listener {
            lcm,
            heard,
            _subs: vec![launch, modules, arms],
        }
    }

    pub fn heard(&self) -> Ref<'_, Heard> {
        self.heard.borrow()
    }

    /// Dispatches until `done` holds; panics naming `what` after `timeout` or if the launcher
    /// exits first.
    pub fn wait_for(
        &self,
        launch: &mut Running,
        what: &str,
        timeout: Duration,
        done: impl Fn(&Heard) -> bool,
    ) {
        let end = Instant::now() + timeout;
        while !done(&self.heard.borrow()) {
            assert!(Instant::now() < end, "timed out waiting for {what}");
            assert!(
                launch.running(),
                "the launcher exited while waiting for {what}"
            );
            self.lcm.handle_timeout(Duration::from_millis(20)).unwrap();
        }
    }

    /// Dispatches what comes for `how_long` (to see that nothing happens meanwhile).
    pub fn dispatch_for(&self, how_long: Duration) {
        let end = Instant::now() + how_long;
        while Instant::now() < end {
            self.lcm.handle_timeout(Duration::from_millis(10)).unwrap();
        }
    }

    /// The run's stack id, from the first LAUNCH_STATUS (waited for).
    pub fn stack_id(&self, launch: &mut Running) -> i64 {
        self.wait_for(launch, "a LAUNCH_STATUS", Duration::from_secs(30), |h| {
            h.launch.is_some()
        });
        self.heard().launch.as_ref().unwrap().stack_id
    }
}
