//! LCM URLs checked without opening anything: `provider://network?key=value&key=value` with
//! the providers and options liblcm 1.3.1 knows. liblcm itself only warns about an unknown
//! option (and then uses its default: `tll=0` is silently "no ttl"), and an unknown provider
//! fails only when an instance is created; [`check_url`] says what is wrong before anything
//! starts (`dualarm launch --check` needs no bus).
//!
//! - `udpm://GROUP:PORT` (both optional: 239.255.76.67:7667): an IPv4 multicast group
//!   (224.0.0.0/4) and a port 1..=65535; options `ttl` (0..=255), `recv_buf_size` (bytes,
//!   1..=2^31−1), `transmit_only` (accepted; obsolete in liblcm, which ignores it).
//! - `tcpq://HOST:PORT` (optional: 127.0.0.1:7700), no options.
//! - `memq://`, nothing after the `://`.
//! - `file://PATH` (required), options `speed` (a finite number ≥ 0), `mode` (r, w or a),
//!   `start_timestamp` (an integer, µs).

use crate::Error;

/// The providers liblcm 1.3.1 is built with that the stack supports.
pub const PROVIDERS: [&str; 4] = ["udpm", "tcpq", "memq", "file"];

fn invalid(url: &str, reason: impl Into<String>) -> Error {
    Error::InvalidUrl {
        url: url.to_string(),
        reason: reason.into(),
    }
}

/// The multicast TTL of a `udpm://` URL (liblcm's default 0 when it names none: the messages
/// never leave the host); `None` for any other provider. Read from a URL [`check_url`] accepts.
pub fn multicast_ttl(url: &str) -> Option<u32> {
    let rest = url.strip_prefix("udpm://")?;
    let ttl = rest
        .split_once('?')
        .map(|(_, q)| q)
        .into_iter()
        .flat_map(|q| q.split('&'))
        .find_map(|pair| pair.strip_prefix("ttl="))
        .and_then(|v| v.parse().ok());
    Some(ttl.unwrap_or(0))
}

/// liblcm's default multicast group and port for a `udpm://` URL that names none.
pub const DEFAULT_UDPM_GROUP: std::net::Ipv4Addr = std::net::Ipv4Addr::new(239, 255, 76, 67);
pub const DEFAULT_UDPM_PORT: u16 = 7667;

/// Where a `udpm://` URL's messages go: its group, port and receive buffer option.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UdpmEndpoint {
    pub group: std::net::Ipv4Addr,
    pub port: u16,
    /// `recv_buf_size`, bytes, when the URL gives it.
    pub recv_buf_size: Option<usize>,
}

/// The endpoint of a `udpm://` URL (checked with [`check_url`] first); `None` for any other
/// provider.
pub fn udpm_endpoint(url: &str) -> Result<Option<UdpmEndpoint>, Error> {
    check_url(url)?;
    let Some(rest) = url.strip_prefix("udpm://") else {
        return Ok(None);
    };
    let (network, query) = rest.split_once('?').unwrap_or((rest, ""));
    let (group, port) = match network.split_once(':') {
        Some((g, p)) => (g, Some(p)),
        None => (network, None),
    };
    // check_url accepted both: they parse.
    let group = if group.is_empty() {
        DEFAULT_UDPM_GROUP
    } else {
        group.parse().map_err(|_| invalid(url, "group"))?
    };
    let port = match port {
        Some(p) => p.parse().map_err(|_| invalid(url, "port"))?,
        None => DEFAULT_UDPM_PORT,
    };
    let recv_buf_size = query
        .split('&')
        .find_map(|pair| pair.strip_prefix("recv_buf_size="))
        .and_then(|v| v.parse().ok());
    Ok(Some(UdpmEndpoint {
        group,
        port,
        recv_buf_size,
    }))
}

/// Checks the form of `url` (provider, network, options); opens nothing.
pub fn check_url(url: &str) -> Result<(), Error> {
    if url.is_empty() {
        return Err(invalid(url, "empty"));
    }
    if let Some(c) = url.chars().find(|c| c.is_whitespace() || c.is_control()) {
        return Err(invalid(
            url,
            format!("contains {c:?} (no whitespace or control characters)"),
        ));
    }
    let Some((provider, rest)) = url.split_once("://") else {
        return Err(invalid(
            url,
            "not of the form provider://network?options (e.g. udpm://239.255.76.67:7667?ttl=0)",
        ));
    };
    let (network, query) = match rest.split_once('?') {
        Some((n, q)) => (n, Some(q)),
        None => (rest, None),
    };
    let mut options = Vec::new();
    if let Some(q) = query {
        for pair in q.split('&') {
            let Some((key, value)) = pair.split_once('=') else {
                return Err(invalid(url, format!("option `{pair}` is not key=value")));
            };
            if key.is_empty() {
                return Err(invalid(url, format!("option `{pair}` has no name")));
            }
            if options.iter().any(|(k, _)| *k == key) {
                return Err(invalid(url, format!("option `{key}` is given twice")));
            }
            options.push((key, value));
        }
    }
    let known: &[&str] = match provider {
        "udpm" => &["ttl", "recv_buf_size", "transmit_only"],
        "tcpq" | "memq" => &[],
        "file" => &["speed", "mode", "start_timestamp"],
        _ => {
            return Err(invalid(
                url,
                format!(
                    "unknown provider `{provider}` (liblcm 1.3.1: {})",
                    PROVIDERS.join(", ")
                ),
            ));
        }
    };
    for (key, value) in &options {
        if !known.contains(key) {
            let expected = if known.is_empty() {
                format!("{provider} takes no options")
            } else {
                format!("{provider} knows {}", known.join(", "))
            };
            return Err(invalid(url, format!("unknown option `{key}` ({expected})")));
        }
        check_option(provider, key, value).map_err(|why| invalid(url, why))?;
    }
    check_network(provider, network).map_err(|why| invalid(url, why))
}

fn check_option(provider: &str, key: &str, value: &str) -> Result<(), String> {
    let integer = |lo: i64, hi: i64| -> Result<(), String> {
        match value.parse::<i64>() {
            Ok(v) if (lo..=hi).contains(&v) => Ok(()),
            _ => Err(format!("`{key}={value}`: an integer in [{lo}, {hi}]")),
        }
    };
    match (provider, key) {
        ("udpm", "ttl") => integer(0, 255),
        ("udpm", "recv_buf_size") => integer(1, i64::from(i32::MAX)),
        ("udpm", "transmit_only") => Ok(()),
        ("file", "speed") => match value.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(()),
            _ => Err(format!("`speed={value}`: a finite number >= 0")),
        },
        ("file", "mode") => match value {
            "r" | "w" | "a" => Ok(()),
            _ => Err(format!("`mode={value}`: r, w or a")),
        },
        ("file", "start_timestamp") => integer(i64::MIN, i64::MAX),
        _ => Ok(()),
    }
}

/// `PORT`: a decimal 1..=65535.
fn port(text: &str) -> Result<(), String> {
    match text.parse::<u16>() {
        Ok(p) if p > 0 && text.bytes().all(|b| b.is_ascii_digit()) => Ok(()),
        _ => Err(format!("port `{text}`: a number in [1, 65535]")),
    }
}

fn check_network(provider: &str, network: &str) -> Result<(), String> {
    match provider {
        "udpm" => {
            if network.is_empty() {
                return Ok(());
            }
            let (group, p) = match network.split_once(':') {
                Some((g, p)) => (g, Some(p)),
                None => (network, None),
            };
            match group.parse::<std::net::Ipv4Addr>() {
                Ok(a) if a.is_multicast() => {}
                Ok(_) => {
                    return Err(format!(
                        "`{group}` is not a multicast group (224.0.0.0 to 239.255.255.255)"
                    ));
                }
                Err(_) => {
                    return Err(format!(
                        "`{group}` is not an IPv4 multicast group (e.g. 239.255.76.67)"
                    ));
                }
            }
            p.map_or(Ok(()), port)
        }
        "tcpq" => {
            if network.is_empty() {
                return Ok(());
            }
            let (host, p) = match network.rsplit_once(':') {
                Some((h, p)) => (h, Some(p)),
                None => (network, None),
            };
            if host.is_empty() {
                return Err(format!("`{network}`: no host before the port"));
            }
            if !host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'))
            {
                return Err(format!("host `{host}`: a host name or an IPv4 address"));
            }
            p.map_or(Ok(()), port)
        }
        "memq" => {
            if network.is_empty() {
                Ok(())
            } else {
                Err(format!(
                    "memq:// takes nothing after the `://`, not `{network}`"
                ))
            }
        }
        "file" => {
            if network.is_empty() {
                Err("file:// needs a path (file:///tmp/run.lcmlog)".into())
            } else {
                Ok(())
            }
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reason(url: &str) -> String {
        match check_url(url) {
            Err(Error::InvalidUrl { reason, .. }) => reason,
            other => panic!("{url}: {other:?}"),
        }
    }

    #[test]
    fn a_udpm_url_names_its_group_port_and_buffer_with_liblcms_defaults() {
        assert_eq!(
            udpm_endpoint("udpm://239.255.76.68:7700?ttl=1&recv_buf_size=4096").unwrap(),
            Some(UdpmEndpoint {
                group: std::net::Ipv4Addr::new(239, 255, 76, 68),
                port: 7700,
                recv_buf_size: Some(4096)
            })
        );
        assert_eq!(
            udpm_endpoint("udpm://").unwrap(),
            Some(UdpmEndpoint {
                group: DEFAULT_UDPM_GROUP,
                port: DEFAULT_UDPM_PORT,
                recv_buf_size: None
            })
        );
        assert_eq!(udpm_endpoint("memq://").unwrap(), None);
        assert!(udpm_endpoint("udpm://10.0.0.1:7667").is_err());
    }

    #[test]
    fn the_urls_the_stack_uses_are_valid() {
        for url in [
            crate::DEFAULT_URL,
            "udpm://239.255.76.67:7667",
            "udpm://239.255.76.67:7690?ttl=0&recv_buf_size=8388608",
            "udpm://",
            "udpm://224.0.0.1",
            "udpm://239.255.76.67:7667?ttl=1&transmit_only=true",
            "memq://",
            "tcpq://",
            "tcpq://localhost:7700",
            "tcpq://10.0.0.2",
            "file:///tmp/run.lcmlog?speed=0&mode=r",
            "file://run.lcmlog?mode=w&start_timestamp=-5",
        ] {
            assert!(check_url(url).is_ok(), "{url}: {:?}", check_url(url));
        }
    }

    #[test]
    fn each_problem_is_named() {
        for (url, want) in [
            ("garbage://%%%", "unknown provider `garbage`"),
            ("mpudpm://239.255.76.67:7667", "unknown provider `mpudpm`"),
            ("239.255.76.67:7667", "not of the form provider://"),
            ("", "empty"),
            ("udpm://239.255.76.67:7667?tll=0", "unknown option `tll`"),
            ("udpm://239.255.76.67:7667?ttl=256", "`ttl=256`"),
            ("udpm://239.255.76.67:7667?ttl=-1", "`ttl=-1`"),
            ("udpm://239.255.76.67:7667?ttl", "not key=value"),
            ("udpm://239.255.76.67:7667?ttl=0&ttl=1", "twice"),
            ("udpm://239.255.76.67:7667?recv_buf_size=0", "recv_buf_size"),
            ("udpm://10.0.0.1:7667", "not a multicast group"),
            ("udpm://239.255.76:7667", "not an IPv4 multicast group"),
            ("udpm://239.255.76.67:0", "port `0`"),
            ("udpm://239.255.76.67:70000", "port `70000`"),
            ("udpm://239.255.76.67:+7667", "port `+7667`"),
            ("udpm://239.255.76.67:7667 ", "' '"),
            ("memq://x", "memq:// takes nothing"),
            ("memq://?a=b", "memq takes no options"),
            ("tcpq://:7700", "no host"),
            ("tcpq://a%b:7700", "host `a%b`"),
            ("file://", "needs a path"),
            ("file://x?speed=nan", "speed=nan"),
            ("file://x?speed=-1", "speed=-1"),
            ("file://x?mode=rw", "mode=rw"),
        ] {
            let r = reason(url);
            assert!(r.contains(want), "{url}: {r}");
        }
        let e = check_url("garbage://%%%").unwrap_err().to_string();
        assert!(e.contains("garbage://%%%"), "{e}");
    }

    #[test]
    fn the_ttl_of_a_multicast_url() {
        assert_eq!(multicast_ttl("udpm://239.255.76.67:7667?ttl=1"), Some(1));
        assert_eq!(
            multicast_ttl("udpm://239.255.76.67:7667?recv_buf_size=4096&ttl=3"),
            Some(3)
        );
        assert_eq!(multicast_ttl("udpm://239.255.76.67:7667"), Some(0));
        assert_eq!(multicast_ttl("udpm://"), Some(0));
        assert_eq!(multicast_ttl("memq://"), None);
        assert_eq!(multicast_ttl("tcpq://127.0.0.1:7700"), None);
    }
}
