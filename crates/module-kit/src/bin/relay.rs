//! `dualarm-relay`: forwards raw bytes between channels, no computation. The smallest
//! module (the runtime's own process test) and the building block of the bare relay
//! graphs the benchmarks compare the stack against.

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use module_kit::{Context, Meta, Module, NoArgs};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Route {
    from: String,
    to: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RelayConfig {
    /// Each message on `from` is republished unchanged on `to`.
    routes: Vec<Route>,
    /// Per-subscription queue capacity (liblcm drops the newest beyond it).
    #[serde(default = "default_capacity")]
    queue_capacity: usize,
}

fn default_capacity() -> usize {
    module_kit::DEFAULT_QUEUE_CAPACITY
}

struct Relay {
    routes: Vec<(String, String)>,
}

impl Module for Relay {
    type Config = RelayConfig;
    type Args = NoArgs;
    type Setup = RelayConfig;
    type Msg = (usize, Vec<u8>);
    const KIND: &'static str = "relay";
    const ABOUT: &'static str = "Forwards raw LCM messages between channels (tests and benchmarks)";

    fn configure(
        c: RelayConfig,
        _: &NoArgs,
        file: &LoadedFile,
        _: &mut FileSet,
    ) -> Result<RelayConfig, ConfigError> {
        let mut v = file.validator();
        v.check(!c.routes.is_empty(), "routes", || {
            "at least one route is needed".into()
        });
        for (i, r) in c.routes.iter().enumerate() {
            v.check(r.from != r.to, format!("routes[{i}].to"), || {
                format!("route {i} would feed itself ({})", r.from)
            });
        }
        v.check(
            (1..=1_000_000).contains(&c.queue_capacity),
            "queue_capacity",
            || format!("must be in [1, 1000000], got {}", c.queue_capacity),
        );
        v.finish()?;
        Ok(c)
    }

    fn new(c: RelayConfig, ctx: &mut Context<Self::Msg>) -> anyhow::Result<Self> {
        ctx.set_queue_capacity(c.queue_capacity);
        for (i, r) in c.routes.iter().enumerate() {
            ctx.subscribe_raw(&r.from, move |m| Some((i, m.data.to_vec())))?;
        }
        Ok(Relay {
            routes: c.routes.into_iter().map(|r| (r.from, r.to)).collect(),
        })
    }

    fn on_message(
        &mut self,
        ctx: &mut Context<Self::Msg>,
        (route, data): Self::Msg,
        _: &Meta,
    ) -> anyhow::Result<()> {
        let to = &self.routes[route].1;
        ctx.publish_raw(to, &data)?;
        Ok(())
    }

    fn stop(&mut self, _: &mut Context<Self::Msg>) -> anyhow::Result<()> {
        Ok(())
    }
}

fn main() {
    module_kit::run::<Relay>()
}
