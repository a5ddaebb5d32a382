//! The launcher's own signals through a signalfd: SIGINT, SIGTERM, SIGHUP (stop) and
//! SIGCHLD (a child exited) are blocked in the main thread before any other thread exists,
//! so every thread inherits the mask and the signals arrive only here.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

use anyhow::Context as _;

pub struct SignalFd {
    fd: OwnedFd,
}

impl SignalFd {
    pub fn install() -> anyhow::Result<SignalFd> {
        // SAFETY: plain libc signal-mask calls on a zeroed sigset.
        unsafe {
            let mut set: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGCHLD] {
                libc::sigaddset(&mut set, sig);
            }
            if libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error()).context("blocking signals");
            }
            let fd = libc::signalfd(-1, &set, libc::SFD_NONBLOCK | libc::SFD_CLOEXEC);
            if fd < 0 {
                return Err(std::io::Error::last_os_error()).context("signalfd");
            }
            Ok(SignalFd {
                fd: OwnedFd::from_raw_fd(fd),
            })
        }
    }

    /// The next pending signal, without blocking.
    pub fn read(&self) -> Option<i32> {
        // SAFETY: reading one siginfo into a correctly sized, zeroed buffer.
        let mut info: libc::signalfd_siginfo = unsafe { std::mem::zeroed() };
        let size = std::mem::size_of::<libc::signalfd_siginfo>();
        let n = unsafe {
            libc::read(
                self.fd.as_raw_fd(),
                &mut info as *mut _ as *mut libc::c_void,
                size,
            )
        };
        (n as usize == size).then_some(info.ssi_signo as i32)
    }

    /// The first pending stop signal (SIGINT, SIGTERM, SIGHUP), discarding SIGCHLD.
    pub fn stop_signal(&self) -> Option<i32> {
        while let Some(sig) = self.read() {
            if sig != libc::SIGCHLD {
                return Some(sig);
            }
        }
        None
    }
}

impl AsRawFd for SignalFd {
    fn as_raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}
