//! [`CanBus`] over a Linux SocketCAN raw socket (the `socketcan` crate).
//!
//! The socket is non-blocking: [`CanBus::try_send`] reports a full transmit queue (ENOBUFS, or EAGAIN from
//! a full socket buffer) as [`BusError::TxQueueFull`] for [`send_with_backoff`](super::send_with_backoff) to
//! retry, and [`CanBus::recv`] waits with `poll()`. The socket subscribes to the controller's error frames
//! (bus-off, restarts, error-warning/passive, TX timeouts, missing ACKs); they arrive as error frames and
//! update [`CanBus::state`]. The bitrate and `restart-ms` are the interface's settings, never the driver's
//! (`ip link set can0 type can bitrate 500000 restart-ms 100`).
//!
//! A limit no user-space driver can lift: frames the kernel accepted before a bus-off stay in the
//! interface's queue and go out after the restart, ahead of the halts queued later. The FSTEP scheme
//! bounds what such a frame can do (one step); taking the interface down and up empties the queue.

use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::time::Duration;

use socketcan::{CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions, StandardId};

use super::{BusError, BusState, CanBus};
use crate::frame::{BusErrorEvent, CanFrame, CanId, ErrorClass, FrameError, FrameKind, MAX_DLEN};

/// Error classes the socket asks the kernel for. Protocol/bus errors are left out: with berr-reporting
/// they arrive per bad frame and would flood the driver.
const ERROR_MASK: ErrorClass = ErrorClass::TX_TIMEOUT
    .union(ErrorClass::CONTROLLER)
    .union(ErrorClass::NO_ACK)
    .union(ErrorClass::BUS_OFF)
    .union(ErrorClass::RESTARTED);

pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
    state: BusState,
}

impl SocketCanBus {
    /// Opens a raw CAN socket on `iface` (`can0`, `vcan0`). Fails where the kernel has no SocketCAN.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let io = |source| BusError::Io {
            context: format!("opening SocketCAN interface {iface}"),
            source,
        };
        let socket = CanSocket::open(iface).map_err(io)?;
        socket.set_nonblocking(true).map_err(io)?;
        socket.set_error_filter(ERROR_MASK.bits()).map_err(io)?;
        Ok(Self {
            socket,
            iface: iface.to_owned(),
            state: BusState::ErrorActive,
        })
    }

    /// The underlying socket, for settings this type does not wrap (filters, timestamps).
    pub fn socket(&self) -> &CanSocket {
        &self.socket
    }
}

impl CanBus for SocketCanBus {
    fn name(&self) -> &str {
        &self.iface
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let frame = to_socketcan(frame)?;
        match self.socket.write_frame(&frame) {
            Ok(()) => Ok(()),
            Err(e)
                if e.raw_os_error() == Some(libc::ENOBUFS)
                    || e.kind() == io::ErrorKind::WouldBlock =>
            {
                Err(BusError::TxQueueFull)
            }
            // The controller is not on the bus (bus-off without restart, or the link is down).
            Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => {
                self.state = BusState::BusOff;
                Err(BusError::BusOff)
            }
            Err(source) => Err(BusError::Io {
                context: format!("writing to {}", self.iface),
                source,
            }),
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let read = if timeout.is_zero() {
            self.socket.read_frame()
        } else {
            self.socket.read_frame_timeout(timeout)
        };
        let frame = match read {
            Ok(f) => from_socketcan(&f).map_err(BusError::Received)?,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) =>
            {
                return Ok(None);
            }
            Err(source) => {
                return Err(BusError::Io {
                    context: format!("reading from {}", self.iface),
                    source,
                });
            }
        };
        if let Some(state) = BusErrorEvent::from_frame(&frame).and_then(|ev| ev.new_state()) {
            self.state = state;
        }
        Ok(Some(frame))
    }

    fn raw_fd(&self) -> Option<RawFd> {
        Some(self.socket.as_raw_fd())
    }

    fn state(&self) -> BusState {
        self.state
    }
}

fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame, BusError> {
    let id = match frame.id() {
        CanId::Standard(id) => StandardId::new(id).map(Id::Standard),
        CanId::Extended(id) => ExtendedId::new(id).map(Id::Extended),
    }
    .ok_or(BusError::Refused(*frame))?;
    let converted = match frame.kind() {
        FrameKind::Data => socketcan::CanFrame::new(id, frame.data()),
        FrameKind::Remote => socketcan::CanFrame::new_remote(id, usize::from(frame.dlc())),
        FrameKind::Error => return Err(BusError::ErrorFrame),
    };
    converted.ok_or(BusError::Refused(*frame))
}

fn from_id(id: Id) -> CanId {
    match id {
        Id::Standard(id) => CanId::Standard(id.as_raw()),
        Id::Extended(id) => CanId::Extended(id.as_raw()),
    }
}

fn from_socketcan(frame: &socketcan::CanFrame) -> Result<CanFrame, FrameError> {
    match frame {
        socketcan::CanFrame::Data(f) => CanFrame::new(from_id(f.id()), f.data()),
        socketcan::CanFrame::Remote(f) => CanFrame::remote(from_id(f.id()), f.dlc() as u8),
        socketcan::CanFrame::Error(f) => {
            let mut data = [0; MAX_DLEN];
            let n = f.data().len().min(MAX_DLEN);
            data[..n].copy_from_slice(&f.data()[..n]);
            CanFrame::error(f.error_bits(), data)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        let frames = [
            CanFrame::standard(0x0E3, &[0x0B, 0x10, 0xCD, 0xCC, 0xCC, 0x3D, 0x66, 0x00]).unwrap(),
            CanFrame::standard(0x100, &[0x07]).unwrap(),
            CanFrame::new(CanId::Extended(0x1234_5678), &[1, 2]).unwrap(),
            CanFrame::remote(CanId::Standard(0x0A1), 8).unwrap(),
        ];
        for f in frames {
            assert_eq!(from_socketcan(&to_socketcan(&f).unwrap()).unwrap(), f);
        }
        let bus_off = BusErrorEvent::new(ErrorClass::BUS_OFF).to_frame();
        assert!(matches!(to_socketcan(&bus_off), Err(BusError::ErrorFrame)));
        let sc =
            socketcan::CanFrame::Error(socketcan::CanErrorFrame::new_error(0x40, &[0; 8]).unwrap());
        assert_eq!(from_socketcan(&sc).unwrap(), bus_off);
    }

    /// Runs everywhere: without SocketCAN (as on this project's machines) or without the interface, opening
    /// fails with an error naming the interface, and never panics.
    #[test]
    fn opening_a_missing_interface_is_an_error() {
        match SocketCanBus::open("nosuchcan7") {
            Err(BusError::Io { context, .. }) => {
                assert!(context.contains("nosuchcan7"), "{context}")
            }
            Err(other) => panic!("{other:?}"),
            Ok(_) => panic!("opened an interface that does not exist"),
        }
    }
}
