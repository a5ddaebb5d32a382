//! A receive-only reader of LCM's UDP multicast protocol that takes datagrams in batches, for
//! observers that must not cost the stack (the Foxglove bridge). liblcm's receive thread
//! wakes for every datagram (a `select`, a `recvmsg`, a copy into its ring buffer, a regex
//! match per subscription at dispatch): some 7 µs of CPU per message, 15 % of a core beside
//! a lockstep run's 25,000 messages a second. [`BatchReceiver`] instead lets the socket queue
//! what arrives and takes all of it with `recvmmsg` when its owner asks (every 10 ms: one
//! wake-up for some 250 datagrams), reassembles fragmented messages ([`Reassembly`], pure)
//! and counts what the kernel dropped (`SO_RXQ_OVFL`). Publishing stays liblcm's.
//!
//! The wire format, as liblcm 1.3 sends it (all integers big-endian):
//! - a message up to 65,499 bytes is one datagram: u32 magic `LC02`, u32 sequence number,
//!   the channel (NUL-terminated), the payload;
//! - a longer one is fragments: u32 magic `LC03`, u32 sequence number, u32 message size, u32
//!   fragment offset (into the payload), u16 fragment number, u16 fragment count; fragment 0
//!   carries the channel (NUL-terminated) before its data. liblcm keeps one message in
//!   fragments per sender: a new one from the same sender abandons the previous.
//!
//! Malformed or forged datagrams (bad magic, no channel, fragments that do not fit their
//! message, oversized messages) are counted and skipped; memory is bounded ([`MAX_PENDING`]
//! senders, [`MAX_PENDING_BYTES`] in all).

use std::collections::HashMap;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

use crate::Error;

/// Magic of a message in one datagram ("LC02").
pub const MAGIC_SHORT: u32 = 0x4c43_3032;
/// Magic of one fragment of a longer message ("LC03").
pub const MAGIC_LONG: u32 = 0x4c43_3033;
/// liblcm's longest channel name (`LCM_MAX_CHANNEL_NAME_LENGTH`), bytes.
pub const MAX_CHANNEL_LEN: usize = 63;
/// The largest fragmented message reassembled, bytes (liblcm's whole fragment store).
pub const MAX_MESSAGE_SIZE: usize = 1 << 24;
/// Senders with a message in fragments at one time.
pub const MAX_PENDING: usize = 64;
/// Bytes of all messages in fragments at one time.
pub const MAX_PENDING_BYTES: usize = 1 << 25;

const SHORT_HEADER: usize = 8;
const LONG_HEADER: usize = 20;

/// Why a datagram was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Malformed {
    /// Shorter than its header.
    Truncated,
    /// Neither `LC02` nor `LC03`.
    Magic(u32),
    /// No NUL-terminated channel of 1..=63 bytes of UTF-8 where one belongs.
    Channel,
    /// Fragment number not below the count, or a message too large to reassemble.
    FragmentHeader,
    /// Fragment data beyond its message's size.
    FragmentOutside,
    /// A fragment already received, or fragments that do not add up to their message.
    FragmentRepeated,
}

/// One datagram, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Datagram<'a> {
    Message { channel: &'a str, data: &'a [u8] },
    Fragment(Fragment<'a>),
}

/// One fragment of a message longer than a datagram.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fragment<'a> {
    pub seqno: u32,
    pub message_size: u32,
    pub offset: u32,
    pub number: u16,
    pub count: u16,
    /// Fragment 0's channel.
    pub channel: Option<&'a str>,
    pub data: &'a [u8],
}

fn be32(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

/// A NUL-terminated channel at the start of `bytes`, and what follows it.
fn channel(bytes: &[u8]) -> Result<(&str, &[u8]), Malformed> {
    let end = bytes
        .iter()
        .take(MAX_CHANNEL_LEN + 1)
        .position(|&b| b == 0)
        .ok_or(Malformed::Channel)?;
    if end == 0 {
        return Err(Malformed::Channel);
    }
    let name = std::str::from_utf8(&bytes[..end]).map_err(|_| Malformed::Channel)?;
    Ok((name, &bytes[end + 1..]))
}

/// Parses one datagram.
pub fn parse(datagram: &[u8]) -> Result<Datagram<'_>, Malformed> {
    if datagram.len() < SHORT_HEADER {
        return Err(Malformed::Truncated);
    }
    match be32(datagram) {
        MAGIC_SHORT => {
            let (channel, data) = channel(&datagram[SHORT_HEADER..])?;
            Ok(Datagram::Message { channel, data })
        }
        MAGIC_LONG => {
            if datagram.len() < LONG_HEADER {
                return Err(Malformed::Truncated);
            }
            let number = u16::from_be_bytes([datagram[16], datagram[17]]);
            let count = u16::from_be_bytes([datagram[18], datagram[19]]);
            let message_size = be32(&datagram[8..]);
            if number >= count || message_size as usize > MAX_MESSAGE_SIZE {
                return Err(Malformed::FragmentHeader);
            }
            let (channel, data) = if number == 0 {
                let (c, d) = channel(&datagram[LONG_HEADER..])?;
                (Some(c), d)
            } else {
                (None, &datagram[LONG_HEADER..])
            };
            let offset = be32(&datagram[12..]);
            if u64::from(offset) + data.len() as u64 > u64::from(message_size) {
                return Err(Malformed::FragmentOutside);
            }
            Ok(Datagram::Fragment(Fragment {
                seqno: be32(&datagram[4..]),
                message_size,
                offset,
                number,
                count,
                channel,
                data,
            }))
        }
        other => Err(Malformed::Magic(other)),
    }
}

/// Counts of a receiver.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReceiveStats {
    pub datagrams: u64,
    /// Whole messages delivered.
    pub messages: u64,
    /// Datagrams skipped as [`Malformed`].
    pub malformed: u64,
    /// Messages in fragments abandoned before complete (a newer message of the same sender
    /// began, or the store of pending messages was full).
    pub incomplete: u64,
    /// Datagrams the kernel dropped because the socket's receive buffer was full.
    pub kernel_drops: u64,
}

/// A message in fragments.
#[derive(Debug)]
struct Pending {
    seqno: u32,
    count: u16,
    channel: Option<String>,
    data: Vec<u8>,
    received: Vec<bool>,
    remaining: u16,
    filled: usize,
}

/// Reassembles fragmented messages, one pending message per sender (as liblcm), bounded.
#[derive(Debug, Default)]
pub struct Reassembly {
    pending: HashMap<SocketAddrV4, Pending>,
    pending_bytes: usize,
}

impl Reassembly {
    /// One datagram from `from`: calls `deliver` with a whole message (a short one, or the
    /// last missing fragment of a long one); counts the rest in `stats`.
    pub fn accept(
        &mut self,
        from: SocketAddrV4,
        datagram: &[u8],
        stats: &mut ReceiveStats,
        deliver: &mut impl FnMut(&str, &[u8]),
    ) {
        stats.datagrams += 1;
        let fragment = match parse(datagram) {
            Ok(Datagram::Message { channel, data }) => {
                stats.messages += 1;
                deliver(channel, data);
                return;
            }
            Ok(Datagram::Fragment(f)) => f,
            Err(_) => {
                stats.malformed += 1;
                return;
            }
        };
        let size = fragment.message_size as usize;
        let same = self.pending.get(&from).is_some_and(|p| {
            p.seqno == fragment.seqno && p.data.len() == size && p.count == fragment.count
        });
        if !same {
            if let Some(old) = self.pending.remove(&from) {
                self.pending_bytes -= old.data.len();
                stats.incomplete += 1;
            }
            if self.pending.len() >= MAX_PENDING || self.pending_bytes + size > MAX_PENDING_BYTES {
                stats.incomplete += 1;
                return;
            }
            self.pending_bytes += size;
            self.pending.insert(
                from,
                Pending {
                    seqno: fragment.seqno,
                    count: fragment.count,
                    channel: None,
                    data: vec![0; size],
                    received: vec![false; usize::from(fragment.count)],
                    remaining: fragment.count,
                    filled: 0,
                },
            );
        }
        let Some(p) = self.pending.get_mut(&from) else {
            return;
        };
        let number = usize::from(fragment.number);
        if p.received[number] {
            stats.malformed += 1;
            return;
        }
        p.received[number] = true;
        p.remaining -= 1;
        if let Some(c) = fragment.channel {
            p.channel = Some(c.to_string());
        }
        let at = fragment.offset as usize;
        p.data[at..at + fragment.data.len()].copy_from_slice(fragment.data);
        p.filled += fragment.data.len();
        if p.remaining > 0 {
            return;
        }
        let Some(p) = self.pending.remove(&from) else {
            return;
        };
        self.pending_bytes -= p.data.len();
        match p.channel {
            Some(channel) if p.filled == p.data.len() => {
                stats.messages += 1;
                deliver(&channel, &p.data);
            }
            _ => stats.malformed += 1,
        }
    }

    /// Messages in fragments now.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }
}

/// Datagrams taken per `recvmmsg` call.
const SLOTS: usize = 32;
/// A slot holds the largest UDP payload.
const SLOT_BYTES: usize = 65_536;
/// Datagrams taken per [`BatchReceiver::drain`] at most (the rest waits for the next): a
/// flood cannot keep the owner in one drain.
pub const MAX_PER_DRAIN: usize = 4096;

/// The receiver: one UDP socket joined to a `udpm://` URL's group, read in batches.
pub struct BatchReceiver {
    fd: OwnedFd,
    url: String,
    slots: Vec<Box<[u8]>>,
    reassembly: Reassembly,
    stats: ReceiveStats,
    /// The kernel's drop counter at the last datagram (it counts from the socket's start).
    drops_seen: u32,
    receive_buffer: usize,
}

fn os_error(url: &str, what: &'static str) -> Error {
    Error::Socket {
        url: url.to_string(),
        what,
        source: std::io::Error::last_os_error(),
    }
}

fn set_int(fd: RawFd, level: i32, name: i32, value: i32) -> bool {
    // SAFETY: setsockopt reads an int from the valid pointer of the given length.
    unsafe {
        libc::setsockopt(
            fd,
            level,
            name,
            (&value as *const i32).cast(),
            std::mem::size_of::<i32>() as libc::socklen_t,
        ) == 0
    }
}

impl BatchReceiver {
    /// Joins the group of `url` (a `udpm://` URL; its `recv_buf_size`, if any, wins over
    /// `receive_buffer`) on the port, as liblcm does (address and port shared with every
    /// other LCM instance of the host). `receive_buffer`: bytes the kernel may queue between
    /// two drains (as root beyond `net.core.rmem_max`; else capped by it).
    pub fn open(url: &str, receive_buffer: usize) -> Result<BatchReceiver, Error> {
        let endpoint = crate::url::udpm_endpoint(url)?.ok_or_else(|| Error::InvalidUrl {
            url: url.to_string(),
            reason: "the batch receiver reads udpm:// URLs only".into(),
        })?;
        // SAFETY: socket() returns a new descriptor or -1.
        let raw = unsafe {
            libc::socket(
                libc::AF_INET,
                libc::SOCK_DGRAM | libc::SOCK_CLOEXEC | libc::SOCK_NONBLOCK,
                0,
            )
        };
        if raw < 0 {
            return Err(os_error(url, "socket"));
        }
        // SAFETY: `raw` is a new descriptor owned by nothing else.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        if !set_int(raw, libc::SOL_SOCKET, libc::SO_REUSEADDR, 1) {
            return Err(os_error(url, "SO_REUSEADDR"));
        }
        // The kernel's count of datagrams dropped for a full buffer, with every datagram.
        if !set_int(raw, libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1) {
            return Err(os_error(url, "SO_RXQ_OVFL"));
        }
        let wanted = i32::try_from(endpoint.recv_buf_size.unwrap_or(receive_buffer))
            .unwrap_or(i32::MAX)
            .max(1);
        if !set_int(raw, libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, wanted) {
            // Not root: as much as net.core.rmem_max allows.
            set_int(raw, libc::SOL_SOCKET, libc::SO_RCVBUF, wanted);
        }
        let address = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: endpoint.port.to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from(Ipv4Addr::UNSPECIFIED).to_be(),
            },
            sin_zero: [0; 8],
        };
        // SAFETY: bind reads a sockaddr_in of the given length.
        let bound = unsafe {
            libc::bind(
                raw,
                (&address as *const libc::sockaddr_in).cast(),
                std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
            )
        };
        if bound != 0 {
            return Err(os_error(url, "bind"));
        }
        let membership = libc::ip_mreq {
            imr_multiaddr: libc::in_addr {
                s_addr: u32::from(endpoint.group).to_be(),
            },
            imr_interface: libc::in_addr {
                s_addr: u32::from(Ipv4Addr::UNSPECIFIED).to_be(),
            },
        };
        // SAFETY: setsockopt reads an ip_mreq of the given length.
        let joined = unsafe {
            libc::setsockopt(
                raw,
                libc::IPPROTO_IP,
                libc::IP_ADD_MEMBERSHIP,
                (&membership as *const libc::ip_mreq).cast(),
                std::mem::size_of::<libc::ip_mreq>() as libc::socklen_t,
            )
        };
        if joined != 0 {
            return Err(os_error(url, "joining the multicast group"));
        }
        let mut actual: i32 = 0;
        let mut len = std::mem::size_of::<i32>() as libc::socklen_t;
        // SAFETY: getsockopt writes at most `len` bytes into `actual`.
        unsafe {
            libc::getsockopt(
                raw,
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&mut actual as *mut i32).cast(),
                &mut len,
            );
        }
        Ok(BatchReceiver {
            fd,
            url: url.to_string(),
            slots: (0..SLOTS)
                .map(|_| vec![0u8; SLOT_BYTES].into_boxed_slice())
                .collect(),
            reassembly: Reassembly::default(),
            stats: ReceiveStats::default(),
            drops_seen: 0,
            // Linux reports twice what it was given (its bookkeeping overhead included).
            receive_buffer: usize::try_from(actual).unwrap_or(0) / 2,
        })
    }

    /// The receive buffer the kernel granted, bytes.
    pub fn receive_buffer(&self) -> usize {
        self.receive_buffer
    }

    pub fn stats(&self) -> &ReceiveStats {
        &self.stats
    }

    /// Takes every datagram queued (at most [`MAX_PER_DRAIN`]) without waiting, calling
    /// `deliver` for each whole message; returns the messages delivered.
    pub fn drain(&mut self, mut deliver: impl FnMut(&str, &[u8])) -> Result<usize, Error> {
        let before = self.stats.messages;
        let mut taken = 0;
        let cmsg_space = 64;
        let mut names = [libc::sockaddr_in {
            sin_family: 0,
            sin_port: 0,
            sin_addr: libc::in_addr { s_addr: 0 },
            sin_zero: [0; 8],
        }; SLOTS];
        let mut controls = [[0u64; 8]; SLOTS];
        while taken < MAX_PER_DRAIN {
            let mut iovecs: Vec<libc::iovec> = self
                .slots
                .iter_mut()
                .map(|s| libc::iovec {
                    iov_base: s.as_mut_ptr().cast(),
                    iov_len: s.len(),
                })
                .collect();
            // SAFETY: mmsghdr is plain data; zeroed is a valid empty header.
            let mut headers: Vec<libc::mmsghdr> =
                (0..SLOTS).map(|_| unsafe { std::mem::zeroed() }).collect();
            for (i, h) in headers.iter_mut().enumerate() {
                h.msg_hdr.msg_name = (&mut names[i] as *mut libc::sockaddr_in).cast();
                h.msg_hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_in>() as u32;
                h.msg_hdr.msg_iov = &mut iovecs[i];
                h.msg_hdr.msg_iovlen = 1;
                h.msg_hdr.msg_control = controls[i].as_mut_ptr().cast();
                h.msg_hdr.msg_controllen = cmsg_space;
            }
            // SAFETY: every header points at a live name, iovec (into a slot) and control
            // buffer of the lengths given; the kernel writes at most those.
            let n = unsafe {
                libc::recvmmsg(
                    self.fd.as_raw_fd(),
                    headers.as_mut_ptr(),
                    SLOTS as u32,
                    libc::MSG_DONTWAIT,
                    std::ptr::null_mut(),
                )
            };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                match e.kind() {
                    std::io::ErrorKind::WouldBlock => break,
                    std::io::ErrorKind::Interrupted => continue,
                    _ => {
                        return Err(Error::Socket {
                            url: self.url.clone(),
                            what: "recvmmsg",
                            source: e,
                        });
                    }
                }
            }
            let n = n as usize;
            for (i, h) in headers.iter().enumerate().take(n) {
                if let Some(drops) = rxq_overflow(&h.msg_hdr) {
                    self.stats.kernel_drops += u64::from(drops.wrapping_sub(self.drops_seen));
                    self.drops_seen = drops;
                }
                let len = (h.msg_len as usize).min(SLOT_BYTES);
                if h.msg_hdr.msg_flags & libc::MSG_TRUNC != 0 {
                    self.stats.datagrams += 1;
                    self.stats.malformed += 1;
                    continue;
                }
                let from = SocketAddrV4::new(
                    Ipv4Addr::from(u32::from_be(names[i].sin_addr.s_addr)),
                    u16::from_be(names[i].sin_port),
                );
                self.reassembly
                    .accept(from, &self.slots[i][..len], &mut self.stats, &mut deliver);
            }
            taken += n;
            if n < SLOTS {
                break;
            }
        }
        Ok((self.stats.messages - before) as usize)
    }
}

impl AsRawFd for BatchReceiver {
    fn as_raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

/// The kernel's drop counter in a received datagram's control data.
fn rxq_overflow(header: &libc::msghdr) -> Option<u32> {
    // SAFETY: the CMSG macros walk the control buffer the kernel filled, within
    // msg_controllen.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(header);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SO_RXQ_OVFL {
                return Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
            }
            c = libc::CMSG_NXTHDR(header, c);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short(channel: &str, data: &[u8]) -> Vec<u8> {
        let mut d = MAGIC_SHORT.to_be_bytes().to_vec();
        d.extend(7u32.to_be_bytes());
        d.extend(channel.as_bytes());
        d.push(0);
        d.extend(data);
        d
    }

    /// The fragments liblcm would send for `data` on `channel`, `per` payload bytes each.
    fn fragments(seqno: u32, channel: &str, data: &[u8], per: usize) -> Vec<Vec<u8>> {
        let chunks: Vec<&[u8]> = data.chunks(per).collect();
        let mut offset = 0u32;
        chunks
            .iter()
            .enumerate()
            .map(|(i, chunk)| {
                let mut d = MAGIC_LONG.to_be_bytes().to_vec();
                d.extend(seqno.to_be_bytes());
                d.extend((data.len() as u32).to_be_bytes());
                d.extend(offset.to_be_bytes());
                d.extend((i as u16).to_be_bytes());
                d.extend((chunks.len() as u16).to_be_bytes());
                if i == 0 {
                    d.extend(channel.as_bytes());
                    d.push(0);
                }
                d.extend(*chunk);
                offset += chunk.len() as u32;
                d
            })
            .collect()
    }

    fn sender(port: u16) -> SocketAddrV4 {
        SocketAddrV4::new(Ipv4Addr::new(10, 0, 0, 1), port)
    }

    fn run(datagrams: &[(SocketAddrV4, Vec<u8>)]) -> (Vec<(String, Vec<u8>)>, ReceiveStats) {
        let mut r = Reassembly::default();
        let mut stats = ReceiveStats::default();
        let mut got = Vec::new();
        for (from, d) in datagrams {
            r.accept(*from, d, &mut stats, &mut |c: &str, m: &[u8]| {
                got.push((c.to_string(), m.to_vec()))
            });
        }
        (got, stats)
    }

    #[test]
    fn short_messages_and_fragments_in_any_order_arrive_whole() {
        let long: Vec<u8> = (0..10_000u32).map(|i| (i % 251) as u8).collect();
        let mut parts = fragments(3, "LAUNCH_CONFIG", &long, 3000);
        parts.swap(0, 2);
        let mut datagrams = vec![(sender(1), short("EE_STATE", b"abc"))];
        datagrams.extend(parts.into_iter().map(|p| (sender(2), p)));
        let (got, stats) = run(&datagrams);
        assert_eq!(
            got,
            vec![
                ("EE_STATE".to_string(), b"abc".to_vec()),
                ("LAUNCH_CONFIG".to_string(), long)
            ]
        );
        assert_eq!(
            (stats.messages, stats.malformed, stats.incomplete),
            (2, 0, 0)
        );
    }

    #[test]
    fn interleaved_senders_are_reassembled_apart_and_a_new_message_abandons_the_old() {
        let a: Vec<u8> = vec![1; 5000];
        let b: Vec<u8> = vec![2; 5000];
        let (fa, fb) = (fragments(1, "A", &a, 2000), fragments(1, "B", &b, 2000));
        let mut datagrams = Vec::new();
        for (x, y) in fa.iter().zip(&fb) {
            datagrams.push((sender(1), x.clone()));
            datagrams.push((sender(2), y.clone()));
        }
        // Sender 1 starts a message, then a newer one before the first is whole.
        let c = vec![3u8; 5000];
        let fc = fragments(9, "C", &c, 2000);
        datagrams.push((sender(1), fragments(8, "C", &c, 2000)[0].clone()));
        datagrams.extend(fc.into_iter().map(|p| (sender(1), p)));
        let (got, stats) = run(&datagrams);
        let names: Vec<&str> = got.iter().map(|(c, _)| c.as_str()).collect();
        assert_eq!(names, ["A", "B", "C"]);
        assert_eq!(got[1].1, b);
        assert_eq!(stats.incomplete, 1, "{stats:?}");
    }

    #[test]
    fn malformed_and_forged_datagrams_are_counted_and_skipped() {
        let good = fragments(5, "X", &[9u8; 3000], 1000);
        let mut outside = good[1].clone();
        outside[12..16].copy_from_slice(&2500u32.to_be_bytes()); // offset + 1000 > 3000
        let mut number = good[1].clone();
        number[16..18].copy_from_slice(&7u16.to_be_bytes()); // fragment 7 of 3
        let mut huge = good[0].clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_be_bytes());
        let bad = [
            b"LC0".to_vec(),
            b"LC99\0\0\0\0CH\0data".to_vec(), // an unknown magic
            short("", b"x"),
            {
                let mut d = MAGIC_SHORT.to_be_bytes().to_vec();
                d.extend([0; 4]);
                d.extend([b'A'; 80]); // no NUL within 63 bytes
                d
            },
            outside,
            number,
            huge,
            good[1][..12].to_vec(),
        ];
        let mut datagrams: Vec<_> = bad.iter().map(|d| (sender(1), d.clone())).collect();
        // A repeated fragment, then the rest: the message still arrives once.
        datagrams.push((sender(2), good[0].clone()));
        datagrams.push((sender(2), good[0].clone()));
        datagrams.push((sender(2), good[1].clone()));
        datagrams.push((sender(2), good[2].clone()));
        let (got, stats) = run(&datagrams);
        assert_eq!(got, vec![("X".to_string(), vec![9u8; 3000])]);
        assert_eq!(stats.malformed, bad.len() as u64 + 1, "{stats:?}");
        assert_eq!(stats.datagrams, datagrams.len() as u64);
    }

    #[test]
    fn pending_messages_are_bounded_per_sender_and_in_bytes() {
        let mut r = Reassembly::default();
        let mut stats = ReceiveStats::default();
        let data = vec![0u8; 1 << 20];
        for port in 0..(MAX_PENDING as u16 + 10) {
            let first = &fragments(1, "BIG", &data, 60_000)[0];
            r.accept(sender(port), first, &mut stats, &mut |_: &str, _: &[u8]| {});
        }
        assert!(r.pending() <= MAX_PENDING);
        assert!(r.pending_bytes <= MAX_PENDING_BYTES);
        assert_eq!(stats.incomplete as usize, MAX_PENDING + 10 - r.pending());
    }
}
