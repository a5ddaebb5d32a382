//! The Foxglove channels of one context: each stack channel as a JSON channel named like the
//! LCM channel, with its type's JSON schema (made on first sight of the channel), and the
//! scene's channels: [`TRANSFORMS`], [`SCENE`] (Foxglove's well-known schemas) and
//! [`FORMATION`] (JSON).

use std::collections::HashMap;
use std::sync::Arc;

use dualarm_bus_tools::dynamic::{Decoded, Types};
use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema, SinkId};

use crate::json;
use crate::scene::{Scene, formation_schema};

/// The frame transforms of every arm.
pub const TRANSFORMS: &str = "/tf";
/// Links, agents, obstacles, workspace, goals.
pub const SCENE: &str = "/scene";
/// e vs ±ρ and the margin per formation component.
pub const FORMATION: &str = "/formation";

/// A stack channel's Foxglove channel and the type it was made for.
struct StackTopic {
    type_index: usize,
    channel: Arc<RawChannel>,
}

pub struct Topics {
    ctx: Arc<Context>,
    types: &'static Types,
    stack: HashMap<String, StackTopic>,
    transforms: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    formation: Arc<RawChannel>,
    /// Messages of another type than their channel's first one: skipped.
    pub type_changes: u64,
}

fn meta(log_time_ns: Option<u64>) -> PartialMetadata {
    PartialMetadata {
        log_time: log_time_ns,
    }
}

impl Topics {
    pub fn new(ctx: &Arc<Context>, types: &'static Types) -> anyhow::Result<Topics> {
        let formation = ctx
            .channel_builder(FORMATION)
            .message_encoding("json")
            .schema(Schema::new(
                "dualarm.formation",
                "jsonschema",
                formation_schema().to_string().into_bytes(),
            ))
            .build_raw()?;
        Ok(Topics {
            ctx: ctx.clone(),
            types,
            stack: HashMap::new(),
            transforms: ctx.channel_builder(TRANSFORMS).build(),
            scene: ctx.channel_builder(SCENE).build(),
            formation,
            type_changes: 0,
        })
    }

    /// Logs one stack message on its channel (`log_time_ns`: the log's time, else now).
    pub fn log_stack(
        &mut self,
        channel: &str,
        decoded: &Decoded,
        log_time_ns: Option<u64>,
    ) -> anyhow::Result<()> {
        self.log_stack_to(channel, decoded, log_time_ns, None)
    }

    /// Makes the channel of a stack channel (advertised to viewers) before its first message
    /// is sent, so a viewer can subscribe in time. Returns whether it was made now.
    pub fn advertise(&mut self, channel: &str, type_index: usize) -> anyhow::Result<bool> {
        let new = !self.stack.contains_key(channel);
        self.topic(channel, type_index)?;
        Ok(new)
    }

    /// Whether a sink (a viewer, an MCAP writer) subscribes to the stack channel: else its
    /// messages need no decoding.
    pub fn subscribed(&self, channel: &str) -> bool {
        self.stack
            .get(channel)
            .is_some_and(|t| t.channel.has_sinks())
    }

    /// Whether a sink subscribes to one of the scene's channels: else no scene is built.
    pub fn scene_subscribed(&self) -> bool {
        self.transforms.has_sinks() || self.scene.has_sinks() || self.formation.has_sinks()
    }

    fn topic(&mut self, channel: &str, type_index: usize) -> anyhow::Result<&StackTopic> {
        if !self.stack.contains_key(channel) {
            let raw = self
                .ctx
                .channel_builder(channel)
                .message_encoding("json")
                .schema(Schema::new(
                    self.types.type_name(type_index),
                    "jsonschema",
                    json::schema(self.types, type_index)
                        .to_string()
                        .into_bytes(),
                ))
                .build_raw()?;
            self.stack.insert(
                channel.to_string(),
                StackTopic {
                    type_index,
                    channel: raw,
                },
            );
        }
        Ok(&self.stack[channel])
    }

    /// [`Topics::log_stack`] to one sink only (`None`: every sink).
    pub fn log_stack_to(
        &mut self,
        channel: &str,
        decoded: &Decoded,
        log_time_ns: Option<u64>,
        sink: Option<SinkId>,
    ) -> anyhow::Result<()> {
        if self.topic(channel, decoded.type_index)?.type_index != decoded.type_index {
            self.type_changes += 1;
            return Ok(());
        }
        let bytes = serde_json::to_vec(&json::value(self.types, decoded))?;
        self.stack[channel]
            .channel
            .log_with_meta_to_sink(&bytes, meta(log_time_ns), sink);
        Ok(())
    }

    /// Logs one scene on the scene's channels.
    pub fn log_scene(&self, scene: &Scene, log_time_ns: Option<u64>) -> anyhow::Result<()> {
        self.transforms
            .log_with_meta(&scene.transforms, meta(log_time_ns));
        self.scene.log_with_meta(&scene.update, meta(log_time_ns));
        if let Some(f) = &scene.formation {
            self.formation
                .log_with_meta(&serde_json::to_vec(f)?, meta(log_time_ns));
        }
        Ok(())
    }
}
