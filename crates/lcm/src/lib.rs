//! Safe Rust API over liblcm 1.3.
//!
//! Layout: [`Lcm`] owns one `lcm_t` (create, publish, subscribe, handle, fileno);
//! [`Subscription`] is the handle a subscribe call returns (dropping it unsubscribes, deferred
//! when that happens inside a handler); [`RawMessage`] is what raw handlers see; typed
//! subscriptions decode with [`Message`] and count what fails to decode per subscription
//! instead of calling the handler; [`eventlog`] writes LCM log files through liblcm's
//! eventlog API and [`logreader`] reads them in pure Rust, bounded against any damage
//! (liblcm's reader crashes on some lengths); [`url`] checks an LCM URL's provider and
//! options without opening it ([`check_url`]); [`udpm`] is a receive-only reader of the
//! `udpm://` wire protocol that takes datagrams in batches, for observers that must not wake
//! for every message (the Foxglove bridge). One [`Error`] type for the crate.
//!
//! Threading: an [`Lcm`] and its subscriptions belong to the thread that created them (the
//! type is neither `Send` nor `Sync`); handlers run on that thread inside
//! [`Lcm::handle_timeout`] and friends. A handler may publish and subscribe; it may drop a
//! [`Subscription`] (the unsubscribe is deferred until dispatch returns, because liblcm
//! 1.3.1 corrupts memory when `lcm_unsubscribe` runs inside a handler). A panicking handler
//! never unwinds into C: the panic is caught, the message counted, and the next handle call
//! returns [`Error::HandlerPanicked`].

pub mod eventlog;
mod lcm;
pub mod logreader;
pub mod udpm;
pub mod url;

pub use crate::lcm::{
    DEFAULT_URL, Lcm, RawMessage, Subscription, SubscriptionStats, effective_url,
};
pub use eventlog::{Event, EventLog};
pub use lcm_codec::{DecodeError, EncodeError, Message};
pub use logreader::{LogContents, LogProblem, LogReader, LogWarning, read_log};
pub use url::check_url;

/// Errors of the LCM binding.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("invalid LCM URL {url:?}: {reason}")]
    InvalidUrl { url: String, reason: String },
    #[error("cannot create LCM instance for {url:?}{hint}")]
    Create { url: String, hint: &'static str },
    #[error("invalid channel name {channel:?}: {reason}")]
    InvalidChannel {
        channel: String,
        reason: &'static str,
    },
    #[error("cannot subscribe to {channel:?}")]
    Subscribe { channel: String },
    #[error("publish on {channel:?} failed")]
    Publish { channel: String },
    #[error("message for {channel:?} is too large ({size} bytes)")]
    MessageTooLarge { channel: String, size: usize },
    #[error("encoding a message for {channel:?}: {source}")]
    Encode {
        channel: String,
        source: EncodeError,
    },
    #[error("lcm_handle failed")]
    Handle,
    #[error("a message handler for {channel:?} panicked: {message}")]
    HandlerPanicked { channel: String, message: String },
    #[error("event log {path:?}: {reason}")]
    EventLog { path: String, reason: String },
    #[error("{url}: {what}: {source}")]
    Socket {
        url: String,
        what: &'static str,
        source: std::io::Error,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
