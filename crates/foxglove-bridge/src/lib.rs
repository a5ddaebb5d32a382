//! The stack seen in Foxglove: `dualarm foxglove` (a live WebSocket bridge) and
//! `dualarm export LOG --mcap FILE` (the same channels and scene from a recorded run).
//!
//! Layout: [`json`] turns any stack message (decoded by fingerprint, `dualarm_bus_tools::dynamic`)
//! into JSON with lcmtypes' field names, and each type into a JSON schema whose descriptions
//! carry the `.lcm` comments (units); [`scene`] is the pure scene builder (messages in;
//! frame transforms of every joint, the links, agents, obstacles, workspace, goals and the
//! plot-ready formation topic out), shared by both outputs; [`topics`] holds the Foxglove
//! channels of one context (a stack channel's JSON channel on first sight, the scene's
//! channels); [`newest`] is the pure hand-over of the live bridge (the raw newest message per
//! channel and the recent arm statuses, bounded); [`bridge`] is the live bridge (an LCM thread
//! that never blocks on the viewer, a decimating publisher that decodes only what a viewer
//! subscribed to); [`mcap`] is the export.

pub mod bridge;
pub mod json;
pub mod mcap;
pub mod newest;
pub mod scene;
pub mod topics;
