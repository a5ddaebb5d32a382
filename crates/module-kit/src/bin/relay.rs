//! `dualarm-relay`: forwards messages between channels, no computation. The smallest module
//! (the runtime's own process test) and the building block of the bare relay graphs that
//! `dualarm bench` compares the stack against (launch/bench/, config/bench/).
//!
//! Three kinds of work, any mix in one process:
//! - `routes`: each message on `from` is republished unchanged on `to`.
//! - `groups`: a message's first 8 bytes are its tag (big-endian i64: the seq of the status
//!   it derives from); like every stack message it carries the stack id at bytes 16..24
//!   (the runtime drops other stacks' messages before the relay sees them). Once a message with the same tag has arrived on every input of a
//!   group (in any order, among the last 64 tags), the group publishes each of its outputs:
//!   the tag and the stack id, zero-padded to `size` bytes; a complete set sent again (a lockstep retry) is
//!   answered again. A stack module's fan-in (kinematics waits for both arm statuses of a
//!   seq, joint-resolution pairs a command with its kept state) without its computation.
//! - `source`: the stand-in for sim-arm. Publishes its outputs tagged with seq k; lockstep
//!   (`--mode lockstep`): the next seq once every input answered k (a re-publication after
//!   `retry_timeout`); real time: a new seq at `rate` Hz whatever came back. Round trips are
//!   measured like sim-arm's (module_kit::latency; MODULE_STATUS counters `seq`, `rt_*`).

use std::collections::BTreeMap;
use std::time::Duration;

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use module_kit::latency::RoundTrips;
use module_kit::{Context, Meta, Module, NoArgs, RunMode, Tick, TickerId};
use serde::Deserialize;

/// Bytes of the tag at the start of every grouped or sourced message.
const TAG: usize = 8;
/// The shortest output: the tag, then up to the stack id's end (bytes 16..24), as in
/// every stack message.
const MIN_SIZE: usize = lcmtypes::header::STACK_ID.end;
/// Round-trip counters are refreshed every this many seqs (and at the stop).
const REPORT_EVERY: i64 = 100;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Route {
    from: String,
    to: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct Output {
    channel: String,
    /// Bytes published (at least 24: the tag, and the stack id at 16..24).
    size: usize,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Group {
    inputs: Vec<String>,
    outputs: Vec<Output>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Source {
    outputs: Vec<Output>,
    /// The answers expected to each seq.
    inputs: Vec<String>,
    /// Hz, real time.
    rate: f64,
    /// s, lockstep: re-publish the current seq when it was not answered in this time.
    retry_timeout: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RelayConfig {
    #[serde(default)]
    routes: Vec<Route>,
    #[serde(default)]
    groups: Vec<Group>,
    #[serde(default)]
    source: Option<Source>,
    /// Per-subscription queue capacity (liblcm drops the newest beyond it).
    #[serde(default = "default_capacity")]
    queue_capacity: usize,
}

fn default_capacity() -> usize {
    module_kit::DEFAULT_QUEUE_CAPACITY
}

enum Msg {
    /// Route index, bytes.
    Route(usize, Vec<u8>),
    /// Tagged input channel index, tag.
    Tagged(usize, i64),
}

/// A preallocated padded message.
struct Padded {
    channel: String,
    bytes: Vec<u8>,
}

impl Padded {
    /// Zeros, with the stack id in its place (set once: only the tag changes).
    fn new(o: &Output, stack_id: i64) -> Padded {
        let mut bytes = vec![0; o.size];
        bytes[lcmtypes::header::STACK_ID].copy_from_slice(&stack_id.to_be_bytes());
        Padded {
            channel: o.channel.clone(),
            bytes,
        }
    }
}

fn publish_tagged(ctx: &mut Context<Msg>, outputs: &mut [Padded], tag: i64) -> anyhow::Result<()> {
    for o in outputs {
        o.bytes[..TAG].copy_from_slice(&tag.to_be_bytes());
        ctx.publish_raw(&o.channel, &o.bytes)?;
    }
    Ok(())
}

/// Tags a group remembers (joint-resolution keeps 64 states).
const GROUP_HISTORY: usize = 64;

/// One remembered tag: arrivals per input, and how often the group fired for it.
struct TagSlot {
    tag: Option<i64>,
    counts: Vec<u32>,
    fired: u32,
}

struct GroupState {
    /// The last GROUP_HISTORY tags, slot `tag mod GROUP_HISTORY` (allocated once: the bare
    /// graph must not do work per message that the stack's modules do not).
    slots: Vec<TagSlot>,
    inputs: usize,
    outputs: Vec<Padded>,
}

impl GroupState {
    fn new(inputs: usize, outputs: Vec<Padded>) -> Self {
        let slots = (0..GROUP_HISTORY)
            .map(|_| TagSlot {
                tag: None,
                counts: vec![0; inputs],
                fired: 0,
            })
            .collect();
        GroupState {
            slots,
            inputs,
            outputs,
        }
    }

    /// Counts an arrival; true when it completes one more set of `tag`.
    fn arrived(&mut self, input: usize, tag: i64) -> bool {
        let slot = &mut self.slots[tag.rem_euclid(GROUP_HISTORY as i64) as usize];
        match slot.tag {
            Some(t) if t == tag => {}
            // Older than the history: forgotten, this arrival alone is the set so far.
            Some(t) if t > tag => return self.inputs == 1,
            _ => {
                slot.tag = Some(tag);
                slot.counts.fill(0);
                slot.fired = 0;
            }
        }
        slot.counts[input] += 1;
        let complete = slot.counts.iter().all(|c| *c > slot.fired);
        if complete {
            slot.fired += 1;
        }
        complete
    }
}

struct SourceState {
    outputs: Vec<Padded>,
    /// Per input: answered the current seq (lockstep).
    answered: Vec<bool>,
    seq: i64,
    round_trips: RoundTrips,
    ticker: TickerId,
    lockstep: bool,
}

/// Where one tagged input channel goes: (group, input) pairs, and the source input it is.
type FanOut = (Vec<(usize, usize)>, Option<usize>);

struct Relay {
    routes: Vec<(String, String)>,
    /// Per tagged input channel.
    fan_out: Vec<FanOut>,
    groups: Vec<GroupState>,
    source: Option<SourceState>,
}

impl Relay {
    fn source_publish(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        let Some(s) = &mut self.source else {
            return Ok(());
        };
        // Stamped as sim-arm stamps (module_kit::latency): as the seq's publication begins.
        s.round_trips.published(s.seq, ctx.now());
        publish_tagged(ctx, &mut s.outputs, s.seq)?;
        ctx.set_counter("seq", s.seq);
        if s.seq % REPORT_EVERY == 0 {
            s.round_trips.report(ctx);
        }
        Ok(())
    }

    fn source_next(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if let Some(s) = &mut self.source {
            s.seq += 1;
            s.answered.fill(false);
            if s.lockstep {
                ctx.restart_ticker(s.ticker);
            }
        }
        self.source_publish(ctx)
    }
}

fn check_outputs(v: &mut dualarm_config::Validator<'_>, key: String, outputs: &[Output]) {
    v.check(!outputs.is_empty(), format!("{key}.outputs"), || {
        "at least one output is needed".into()
    });
    for (j, o) in outputs.iter().enumerate() {
        v.check(
            (MIN_SIZE..=60_000).contains(&o.size),
            format!("{key}.outputs[{j}].size"),
            || format!("must be in [{MIN_SIZE}, 60000] bytes, got {}", o.size),
        );
    }
}

impl Module for Relay {
    type Config = RelayConfig;
    type Args = NoArgs;
    type Setup = RelayConfig;
    type Msg = Msg;
    const KIND: &'static str = "relay";
    const ABOUT: &'static str = "Forwards raw LCM messages between channels (tests and benchmarks)";

    fn configure(
        c: RelayConfig,
        _: &NoArgs,
        file: &LoadedFile,
        _: &mut FileSet,
    ) -> Result<RelayConfig, ConfigError> {
        let mut v = file.validator();
        v.check(
            !c.routes.is_empty() || !c.groups.is_empty() || c.source.is_some(),
            "routes",
            || "at least one route, group or source is needed".into(),
        );
        for (i, r) in c.routes.iter().enumerate() {
            v.check(r.from != r.to, format!("routes[{i}].to"), || {
                format!("route {i} would feed itself ({})", r.from)
            });
        }
        for (i, g) in c.groups.iter().enumerate() {
            v.check(!g.inputs.is_empty(), format!("groups[{i}].inputs"), || {
                "at least one input is needed".into()
            });
            check_outputs(&mut v, format!("groups[{i}]"), &g.outputs);
        }
        if let Some(s) = &c.source {
            v.check((1..=64).contains(&s.inputs.len()), "source.inputs", || {
                format!("1 to 64 inputs, got {}", s.inputs.len())
            });
            check_outputs(&mut v, "source".into(), &s.outputs);
            v.check(
                s.rate.is_finite() && (0.1..=100_000.0).contains(&s.rate),
                "source.rate",
                || format!("must be in [0.1, 100000] Hz, got {}", s.rate),
            );
            v.check(
                s.retry_timeout.is_finite() && s.retry_timeout > 0.0 && s.retry_timeout <= 3600.0,
                "source.retry_timeout",
                || format!("must be in (0, 3600] s, got {}", s.retry_timeout),
            );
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
        let stack_id = ctx.stack_id();
        for (i, r) in c.routes.iter().enumerate() {
            ctx.subscribe_raw(&r.from, move |m| Some(Msg::Route(i, m.data.to_vec())))?;
        }
        // One subscription per tagged input channel, whatever groups and source share it.
        let mut index: BTreeMap<String, usize> = BTreeMap::new();
        let mut fan_out: Vec<FanOut> = Vec::new();
        let mut channel_names = Vec::new();
        let mut slot = |name: &str| -> usize {
            *index.entry(name.to_string()).or_insert_with(|| {
                fan_out.push((Vec::new(), None));
                channel_names.push(name.to_string());
                fan_out.len() - 1
            })
        };
        let mut links = Vec::new();
        for (g, group) in c.groups.iter().enumerate() {
            for (k, input) in group.inputs.iter().enumerate() {
                links.push((slot(input), Some((g, k)), None));
            }
        }
        if let Some(s) = &c.source {
            for (k, input) in s.inputs.iter().enumerate() {
                links.push((slot(input), None, Some(k)));
            }
        }
        for (ch, group_input, source_input) in links {
            if let Some(gi) = group_input {
                fan_out[ch].0.push(gi);
            }
            if source_input.is_some() {
                fan_out[ch].1 = source_input;
            }
        }
        for (ch, name) in channel_names.iter().enumerate() {
            // The runtime's stack filter passes only messages of at least 24 bytes.
            ctx.subscribe_raw(name, move |m| {
                let tag = m.data.get(..TAG)?.try_into().ok()?;
                Some(Msg::Tagged(ch, i64::from_be_bytes(tag)))
            })?;
        }
        let groups = c
            .groups
            .iter()
            .map(|g| {
                let outputs = g.outputs.iter().map(|o| Padded::new(o, stack_id)).collect();
                GroupState::new(g.inputs.len(), outputs)
            })
            .collect();
        let lockstep = ctx.mode() == RunMode::Lockstep;
        let source = c.source.as_ref().map(|s| {
            let period = if lockstep {
                Duration::from_secs_f64(s.retry_timeout)
            } else {
                Duration::from_secs_f64(1.0 / s.rate)
            };
            SourceState {
                outputs: s.outputs.iter().map(|o| Padded::new(o, stack_id)).collect(),
                answered: vec![false; s.inputs.len()],
                seq: 0,
                round_trips: RoundTrips::new(s.inputs.len()),
                ticker: ctx.add_ticker(period),
                lockstep,
            }
        });
        Ok(Relay {
            routes: c.routes.into_iter().map(|r| (r.from, r.to)).collect(),
            fan_out,
            groups,
            source,
        })
    }

    fn start(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if let Some(s) = &self.source {
            ctx.restart_ticker(s.ticker);
        }
        self.source_publish(ctx)
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        let (ch, tag) = match msg {
            Msg::Route(route, data) => {
                let to = &self.routes[route].1;
                ctx.publish_raw(to, &data)?;
                return Ok(());
            }
            Msg::Tagged(ch, tag) => (ch, tag),
        };
        for &(g, k) in &self.fan_out[ch].0 {
            let group = &mut self.groups[g];
            if group.arrived(k, tag) {
                publish_tagged(ctx, &mut group.outputs, tag)?;
            }
        }
        if let (Some(k), Some(s)) = (self.fan_out[ch].1, &mut self.source) {
            s.round_trips.answered(k, tag, meta.received);
            if s.lockstep && tag == s.seq && !ctx.is_held() {
                s.answered[k] = true;
                if s.answered.iter().all(|a| *a) {
                    self.source_next(ctx)?;
                }
            }
        }
        Ok(())
    }

    fn on_tick(&mut self, ctx: &mut Context<Msg>, _: &Tick) -> anyhow::Result<()> {
        match &self.source {
            Some(s) if s.lockstep => self.source_publish(ctx),
            Some(_) if !ctx.is_held() => self.source_next(ctx),
            _ => Ok(()),
        }
    }

    fn stop(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if let Some(s) = &mut self.source {
            s.round_trips.report(ctx);
        }
        Ok(())
    }
}

fn main() {
    module_kit::run::<Relay>()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn group(inputs: usize) -> GroupState {
        GroupState::new(inputs, Vec::new())
    }

    #[test]
    fn a_group_fires_once_per_complete_set_in_any_order() {
        let mut g = group(2);
        // Tag 2 overtakes tag 1 on input 1.
        assert!(!g.arrived(1, 2));
        assert!(!g.arrived(0, 1));
        assert!(g.arrived(0, 2));
        assert!(g.arrived(1, 1));
        // A retry of a complete set is answered again, a lone repeat is not.
        assert!(!g.arrived(0, 1));
        assert!(g.arrived(1, 1));
        assert!(!g.arrived(0, 2));
    }

    #[test]
    fn a_group_forgets_tags_beyond_its_history() {
        let mut g = group(2);
        g.arrived(0, 0);
        for tag in 1..=GROUP_HISTORY as i64 {
            assert!(!g.arrived(0, tag));
        }
        // Tag 0 was forgotten: its late partner starts a new set.
        assert!(!g.arrived(1, 0));
        // The last GROUP_HISTORY tags are remembered.
        assert!((1..=GROUP_HISTORY as i64).all(|tag| g.arrived(1, tag)));
    }
}
