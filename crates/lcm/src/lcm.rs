//! The `Lcm` instance, subscriptions and dispatch.

use std::cell::{Cell, RefCell};
use std::ffi::{CStr, CString, c_char, c_void};
use std::os::fd::{AsRawFd, RawFd};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::ptr::NonNull;
use std::rc::Rc;
use std::time::Duration;

use lcm_codec::{DecodeError, Message};
use lcm_sys as sys;

use crate::{Error, Result};

/// liblcm's default provider when neither an URL nor `LCM_DEFAULT_URL` is given.
pub const DEFAULT_URL: &str = "udpm://239.255.76.67:7667?ttl=0";

/// Longest channel name LCM's UDP multicast provider accepts.
const MAX_CHANNEL_LEN: usize = 63;

/// A received message as a raw handler sees it. The data is only valid during the call.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    pub channel: &'a str,
    pub data: &'a [u8],
    /// Receive time (µs since the epoch) as liblcm stamped it.
    pub recv_utime: i64,
}

/// Counters of one subscription.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SubscriptionStats {
    /// Messages delivered to this subscription by liblcm.
    pub received: u64,
    /// Messages that failed to decode (wrong fingerprint, truncated, trailing bytes, bad
    /// length); the handler was not called for them.
    pub decode_errors: u64,
    pub last_decode_error: Option<DecodeError>,
    /// Handler invocations that panicked.
    pub panics: u64,
}

type Handler = Box<dyn FnMut(&RawMessage<'_>) -> std::result::Result<(), DecodeError>>;

/// What liblcm's `user_data` points to; lives in a `Box` so its address is stable.
struct Slot {
    c_sub: Cell<*mut sys::lcm_subscription_t>,
    inner: *const Inner,
    handler: RefCell<Handler>,
    stats: RefCell<SubscriptionStats>,
}

struct Inner {
    lcm: NonNull<sys::lcm_t>,
    url: String,
    /// > 0 while liblcm is dispatching (inside lcm_handle*).
    dispatch_depth: Cell<u32>,
    /// Slots whose handle was dropped during dispatch: unsubscribed after dispatch returns.
    /// Boxed on purpose: liblcm holds their addresses until the unsubscribe.
    #[allow(clippy::vec_box)]
    deferred: RefCell<Vec<Box<Slot>>>,
    /// The first handler panic since the last handle call returned (channel, message).
    panic: RefCell<Option<(String, String)>>,
    decode_errors: Cell<u64>,
    publish_buf: RefCell<Vec<u8>>,
}

impl Inner {
    fn unsubscribe_now(&self, slot: Box<Slot>) {
        let sub = slot.c_sub.replace(std::ptr::null_mut());
        if !sub.is_null() {
            // SAFETY: not dispatching (checked by callers), the subscription belongs to this lcm_t.
            unsafe { sys::lcm_unsubscribe(self.lcm.as_ptr(), sub) };
        }
        drop(slot);
    }

    fn run_deferred(&self) {
        let slots: Vec<Box<Slot>> = std::mem::take(&mut *self.deferred.borrow_mut());
        for slot in slots {
            self.unsubscribe_now(slot);
        }
    }
}

impl Drop for Inner {
    fn drop(&mut self) {
        self.run_deferred();
        // SAFETY: every Subscription holds an Rc<Inner>, so none is left; lcm_t is ours.
        unsafe { sys::lcm_destroy(self.lcm.as_ptr()) };
    }
}

/// One LCM instance (an `lcm_t`). Not `Send`: use it from the thread that created it.
pub struct Lcm {
    inner: Rc<Inner>,
}

/// A live subscription. Dropping it unsubscribes (deferred if inside a handler).
pub struct Subscription {
    inner: Rc<Inner>,
    slot: Option<Box<Slot>>,
    channel: String,
}

unsafe extern "C" fn trampoline(
    rbuf: *const sys::lcm_recv_buf_t,
    channel: *const c_char,
    user: *mut c_void,
) {
    // SAFETY: user_data is the Box<Slot> registered with this subscription; liblcm passes
    // valid rbuf/channel pointers for the duration of the call.
    let slot = unsafe { &*(user as *const Slot) };
    // SAFETY: liblcm passes a valid receive buffer for the duration of the call.
    let rbuf = unsafe { &*rbuf };
    // SAFETY: the channel is a NUL-terminated string valid for the duration of the call.
    let channel = unsafe { CStr::from_ptr(channel) }.to_string_lossy();
    let data: &[u8] = if rbuf.data.is_null() || rbuf.data_size == 0 {
        &[]
    } else {
        // SAFETY: `data` points to `data_size` bytes valid for the duration of the call.
        unsafe { std::slice::from_raw_parts(rbuf.data as *const u8, rbuf.data_size as usize) }
    };
    let msg = RawMessage {
        channel: &channel,
        data,
        recv_utime: rbuf.recv_utime,
    };
    slot.stats.borrow_mut().received += 1;
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        let mut handler = slot.handler.borrow_mut();
        (handler)(&msg)
    }));
    // SAFETY: Inner outlives every slot (slots are freed before lcm_destroy).
    let inner = unsafe { &*slot.inner };
    match outcome {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            let mut stats = slot.stats.borrow_mut();
            stats.decode_errors += 1;
            stats.last_decode_error = Some(e);
            inner.decode_errors.set(inner.decode_errors.get() + 1);
        }
        Err(payload) => {
            slot.stats.borrow_mut().panics += 1;
            let text = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "non-string panic payload".to_string());
            let mut first = inner.panic.borrow_mut();
            if first.is_none() {
                *first = Some((channel.to_string(), text));
            }
        }
    }
}

fn channel_cstring(channel: &str, max_len: Option<usize>) -> Result<CString> {
    if channel.is_empty() {
        return Err(Error::InvalidChannel {
            channel: channel.into(),
            reason: "empty",
        });
    }
    if let Some(max) = max_len
        && channel.len() > max
    {
        return Err(Error::InvalidChannel {
            channel: channel.into(),
            reason: "longer than 63 bytes",
        });
    }
    CString::new(channel).map_err(|_| Error::InvalidChannel {
        channel: channel.into(),
        reason: "contains NUL",
    })
}

/// The URL an instance for `url` opens, as liblcm picks it: `url` unless empty, else
/// `$LCM_DEFAULT_URL` unless empty, else [`DEFAULT_URL`].
pub fn effective_url(url: Option<&str>) -> String {
    match url {
        Some(u) if !u.is_empty() => u.to_string(),
        _ => std::env::var("LCM_DEFAULT_URL")
            .ok()
            .filter(|u| !u.is_empty())
            .unwrap_or_else(|| DEFAULT_URL.to_string()),
    }
}

impl Lcm {
    /// Creates an instance for `url`; `None` means `$LCM_DEFAULT_URL`, else [`DEFAULT_URL`].
    pub fn new(url: Option<&str>) -> Result<Lcm> {
        let url = effective_url(url);
        let c_url = CString::new(url.clone()).map_err(|_| Error::Create {
            url: url.clone(),
            hint: "",
        })?;
        // SAFETY: c_url is a valid C string for the call.
        let ptr = unsafe { sys::lcm_create(c_url.as_ptr()) };
        let lcm = NonNull::new(ptr).ok_or_else(|| Error::Create {
            hint: if url.starts_with("udpm") {
                " (udpm needs multicast on the interface; on loopback run as root: \
                 ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo)"
            } else {
                ""
            },
            url: url.clone(),
        })?;
        Ok(Lcm {
            inner: Rc::new(Inner {
                lcm,
                url,
                dispatch_depth: Cell::new(0),
                deferred: RefCell::new(Vec::new()),
                panic: RefCell::new(None),
                decode_errors: Cell::new(0),
                publish_buf: RefCell::new(Vec::with_capacity(4096)),
            }),
        })
    }

    /// The URL this instance was created with.
    pub fn url(&self) -> &str {
        &self.inner.url
    }

    /// Publishes raw bytes.
    pub fn publish_raw(&self, channel: &str, data: &[u8]) -> Result<()> {
        let c_channel = channel_cstring(channel, Some(MAX_CHANNEL_LEN))?;
        let len = u32::try_from(data.len()).map_err(|_| Error::MessageTooLarge {
            channel: channel.into(),
            size: data.len(),
        })?;
        // SAFETY: pointers valid for the call; liblcm copies the data.
        let rc = unsafe {
            sys::lcm_publish(
                self.inner.lcm.as_ptr(),
                c_channel.as_ptr(),
                data.as_ptr() as *const c_void,
                len,
            )
        };
        if rc != 0 {
            return Err(Error::Publish {
                channel: channel.into(),
            });
        }
        Ok(())
    }

    /// Encodes and publishes a typed message (the encode buffer is reused between calls).
    pub fn publish<T: Message>(&self, channel: &str, msg: &T) -> Result<()> {
        let encode_err = |source| Error::Encode {
            channel: channel.into(),
            source,
        };
        match self.inner.publish_buf.try_borrow_mut() {
            Ok(mut buf) => {
                msg.encode_into(&mut buf).map_err(encode_err)?;
                self.publish_raw(channel, &buf)
            }
            // Only when a publish re-enters itself (not possible today); stay correct anyway.
            Err(_) => self.publish_raw(channel, &msg.encode().map_err(encode_err)?),
        }
    }

    /// Subscribes a raw handler to `channel_regex` (anchored by liblcm as `^…$`).
    pub fn subscribe_raw<F>(&self, channel_regex: &str, mut handler: F) -> Result<Subscription>
    where
        F: FnMut(&RawMessage<'_>) + 'static,
    {
        self.subscribe_inner(
            channel_regex,
            Box::new(move |m| {
                handler(m);
                Ok(())
            }),
        )
    }

    /// Subscribes a raw handler that may refuse a message as undecodable: an `Err` is
    /// counted like a typed subscription's decode error (on the subscription and in
    /// [`Lcm::decode_errors`]). For handlers that look at the bytes before decoding them.
    pub fn subscribe_raw_checked<F>(&self, channel_regex: &str, handler: F) -> Result<Subscription>
    where
        F: FnMut(&RawMessage<'_>) -> std::result::Result<(), DecodeError> + 'static,
    {
        self.subscribe_inner(channel_regex, Box::new(handler))
    }

    /// Subscribes a typed handler. Messages that fail to decode are counted on the
    /// subscription (and in [`Lcm::decode_errors`]) and never reach the handler.
    pub fn subscribe<T, F>(&self, channel_regex: &str, mut handler: F) -> Result<Subscription>
    where
        T: Message + 'static,
        F: FnMut(&str, T) + 'static,
    {
        self.subscribe_inner(
            channel_regex,
            Box::new(move |m| {
                let msg = T::decode(m.data)?;
                handler(m.channel, msg);
                Ok(())
            }),
        )
    }

    fn subscribe_inner(&self, channel_regex: &str, handler: Handler) -> Result<Subscription> {
        let c_channel = channel_cstring(channel_regex, None)?;
        let slot = Box::new(Slot {
            c_sub: Cell::new(std::ptr::null_mut()),
            inner: Rc::as_ptr(&self.inner),
            handler: RefCell::new(handler),
            stats: RefCell::new(SubscriptionStats::default()),
        });
        // SAFETY: the slot outlives the C subscription (freed only after lcm_unsubscribe).
        let sub = unsafe {
            sys::lcm_subscribe(
                self.inner.lcm.as_ptr(),
                c_channel.as_ptr(),
                Some(trampoline),
                &*slot as *const Slot as *mut c_void,
            )
        };
        if sub.is_null() {
            return Err(Error::Subscribe {
                channel: channel_regex.into(),
            });
        }
        slot.c_sub.set(sub);
        Ok(Subscription {
            inner: self.inner.clone(),
            slot: Some(slot),
            channel: channel_regex.to_string(),
        })
    }

    /// Waits up to `timeout` for one message and dispatches it. Returns whether a message
    /// was handled. `Duration::ZERO` does not block. Errors if a handler panicked.
    pub fn handle_timeout(&self, timeout: Duration) -> Result<bool> {
        // Round up so a sub-millisecond wait does not become a busy poll.
        let ms = if timeout.is_zero() {
            0
        } else {
            timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32
        };
        // SAFETY: `dispatch` passes the live instance and guards against re-entry.
        let rc = self.dispatch(|lcm| unsafe { sys::lcm_handle_timeout(lcm, ms) })?;
        Ok(rc > 0)
    }

    /// Blocks until one message is dispatched.
    pub fn handle(&self) -> Result<()> {
        // SAFETY: `dispatch` passes the live instance and guards against re-entry.
        self.dispatch(|lcm| unsafe { sys::lcm_handle(lcm) })?;
        Ok(())
    }

    /// Dispatches every message already queued, without blocking; returns how many.
    pub fn drain(&self) -> Result<usize> {
        let mut n = 0;
        while self.handle_timeout(Duration::ZERO)? {
            n += 1;
        }
        Ok(n)
    }

    /// Dispatches queued messages, at most `max`, without blocking (bounds the work one
    /// poll-loop iteration does under a flood).
    pub fn drain_at_most(&self, max: usize) -> Result<usize> {
        let mut n = 0;
        while n < max && self.handle_timeout(Duration::ZERO)? {
            n += 1;
        }
        Ok(n)
    }

    fn dispatch(&self, call: impl FnOnce(*mut sys::lcm_t) -> i32) -> Result<i32> {
        let inner = &self.inner;
        if inner.dispatch_depth.get() > 0 {
            // liblcm forbids lcm_handle from a handler.
            return Err(Error::Handle);
        }
        inner.dispatch_depth.set(1);
        let rc = call(inner.lcm.as_ptr());
        inner.dispatch_depth.set(0);
        inner.run_deferred();
        if let Some((channel, message)) = inner.panic.borrow_mut().take() {
            return Err(Error::HandlerPanicked { channel, message });
        }
        if rc < 0 {
            return Err(Error::Handle);
        }
        Ok(rc)
    }

    /// The file descriptor to poll: readable while messages are queued.
    pub fn fileno(&self) -> RawFd {
        // SAFETY: valid lcm_t.
        unsafe { sys::lcm_get_fileno(self.inner.lcm.as_ptr()) }
    }

    /// Messages that failed to decode, over every typed subscription of this instance.
    pub fn decode_errors(&self) -> u64 {
        self.inner.decode_errors.get()
    }
}

impl AsRawFd for Lcm {
    fn as_raw_fd(&self) -> RawFd {
        self.fileno()
    }
}

impl Subscription {
    /// The channel regex subscribed to.
    pub fn channel(&self) -> &str {
        &self.channel
    }

    /// Counters: received, decode errors (with the last one), handler panics.
    pub fn stats(&self) -> SubscriptionStats {
        self.slot
            .as_ref()
            .map(|s| s.stats.borrow().clone())
            .unwrap_or_default()
    }

    /// Messages this subscription queues before liblcm drops the newest (default 30;
    /// 0 = unlimited).
    pub fn set_queue_capacity(&self, capacity: usize) -> Result<()> {
        let slot = self.slot.as_ref().ok_or(Error::Subscribe {
            channel: self.channel.clone(),
        })?;
        let cap = i32::try_from(capacity).unwrap_or(i32::MAX);
        // SAFETY: live subscription of this lcm_t.
        let rc = unsafe { sys::lcm_subscription_set_queue_capacity(slot.c_sub.get(), cap) };
        if rc != 0 {
            return Err(Error::Subscribe {
                channel: self.channel.clone(),
            });
        }
        Ok(())
    }
}

impl Drop for Subscription {
    fn drop(&mut self) {
        if let Some(slot) = self.slot.take() {
            if self.inner.dispatch_depth.get() > 0 {
                self.inner.deferred.borrow_mut().push(slot);
            } else {
                self.inner.unsubscribe_now(slot);
            }
        }
    }
}
