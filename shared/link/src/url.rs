//! Connection strings in MAVProxy's / the `mavlink` crate's form, parsed into
//! a typed [`LinkUrl`].
//!
//! | string | meaning |
//! |---|---|
//! | `udpin:0.0.0.0:14550` | UDP server: bind here, reply to whoever sent last |
//! | `udpout:127.0.0.1:14550` | UDP client: send to this address |
//! | `udpbcast:192.168.1.255:14550` | UDP client allowed to send to a broadcast address |
//! | `tcpin:0.0.0.0:5760` | TCP server: listen here, accept one client |
//! | `tcpout:127.0.0.1:5760` | TCP client: connect to this address |
//! | `serial:/dev/ttyACM0:921600` | serial port (`serial:COM3:57600` on Windows), baud rate in bit/s |
//!
//! Hosts are names or IP literals; IPv6 literals need brackets
//! (`udpin:[::]:14550`). Port 0 ("any free port") is accepted for the
//! server forms only. [`LinkUrl`]'s `Display` gives back the canonical string,
//! and `parse(display(url)) == url` for every valid URL.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A parsed MAVLink connection string. See the [module documentation](self)
/// for the accepted forms.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum LinkUrl {
    /// `udpin:HOST:PORT` — bind a UDP socket on `HOST:PORT` and answer the
    /// most recent sender.
    UdpIn {
        /// Local address to bind (name or IP literal; IPv6 in brackets).
        host: String,
        /// Local UDP port; 0 picks a free port.
        port: u16,
    },
    /// `udpout:HOST:PORT` — send to `HOST:PORT` from an ephemeral local port.
    UdpOut {
        /// Destination host (name or IP literal; IPv6 in brackets).
        host: String,
        /// Destination UDP port (1–65535).
        port: u16,
    },
    /// `udpbcast:HOST:PORT` — like `udpout`, with `SO_BROADCAST` set so the
    /// destination may be a broadcast address.
    UdpBcast {
        /// Destination (broadcast) address.
        host: String,
        /// Destination UDP port (1–65535).
        port: u16,
    },
    /// `tcpin:HOST:PORT` — listen on `HOST:PORT` and accept one client.
    TcpIn {
        /// Local address to listen on.
        host: String,
        /// Local TCP port; 0 picks a free port.
        port: u16,
    },
    /// `tcpout:HOST:PORT` — connect to a TCP server (e.g. ArduPilot SITL on 5760).
    TcpOut {
        /// Server host.
        host: String,
        /// Server TCP port (1–65535).
        port: u16,
    },
    /// `serial:DEVICE:BAUD` — a serial port, 8N1, no flow control.
    Serial {
        /// Device name: `/dev/ttyACM0`, `/dev/serial/by-id/…`, `COM3`.
        device: String,
        /// Baud rate, bit/s (> 0).
        baud: u32,
    },
}

/// What is wrong with a connection string, phrased as what to fix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UrlError {
    /// The string has no `scheme:` prefix.
    #[error("'{0}' has no scheme; write e.g. udpin:0.0.0.0:14550, tcpout:127.0.0.1:5760 or serial:/dev/ttyACM0:921600")]
    MissingScheme(String),
    /// The scheme is not one we know.
    #[error("unknown scheme '{scheme}'; use udpin:, udpout:, udpbcast:, tcpin:, tcpout: or serial:{hint}")]
    UnknownScheme {
        /// The scheme as written.
        scheme: String,
        /// Extra advice for schemes other tools accept (MAVProxy's `udp:`, `tcp:`).
        hint: &'static str,
    },
    /// `HOST:PORT` has no `:PORT`.
    #[error("'{0}' has no port; write HOST:PORT, e.g. 127.0.0.1:14550")]
    MissingPort(String),
    /// The host part is empty.
    #[error("the host in '{0}' is empty; write e.g. 0.0.0.0 to listen on every interface")]
    EmptyHost(String),
    /// An IPv6 literal without brackets (ambiguous with the port separator).
    #[error("IPv6 address in '{0}' needs brackets, e.g. [::1]:14550")]
    UnbracketedIpv6(String),
    /// The host contains whitespace or other characters no host name has.
    #[error("host '{0}' contains characters that are not allowed in a host name")]
    InvalidHost(String),
    /// The port is not a number in 0–65535.
    #[error("port '{0}' is not a number in 0–65535")]
    InvalidPort(String),
    /// Port 0 where a destination port is needed.
    #[error("{scheme}: needs a destination port other than 0")]
    ZeroPort {
        /// The scheme that needs a real port.
        scheme: &'static str,
    },
    /// `serial:DEVICE` without `:BAUD`.
    #[error("serial port '{0}' has no baud rate; write serial:{0}:921600 (or the rate the autopilot's SERIALn_BAUD / TELEM port uses)")]
    MissingBaud(String),
    /// The baud rate is not a positive number.
    #[error("baud rate '{0}' is not a positive number (e.g. 57600, 115200, 921600)")]
    InvalidBaud(String),
    /// `serial::BAUD` — the device name is empty.
    #[error("the serial device name is empty; write e.g. serial:/dev/ttyACM0:921600 or serial:COM3:57600")]
    EmptyDevice,
}

impl LinkUrl {
    /// The scheme as written in the canonical string (`"udpin"`, …, `"serial"`).
    pub fn scheme(&self) -> &'static str {
        match self {
            LinkUrl::UdpIn { .. } => "udpin",
            LinkUrl::UdpOut { .. } => "udpout",
            LinkUrl::UdpBcast { .. } => "udpbcast",
            LinkUrl::TcpIn { .. } => "tcpin",
            LinkUrl::TcpOut { .. } => "tcpout",
            LinkUrl::Serial { .. } => "serial",
        }
    }

    /// True for the forms that wait for a peer (`udpin`, `tcpin`).
    pub fn is_server(&self) -> bool {
        matches!(self, LinkUrl::UdpIn { .. } | LinkUrl::TcpIn { .. })
    }

    /// True for the UDP forms (datagrams: no connection to lose).
    pub fn is_udp(&self) -> bool {
        matches!(
            self,
            LinkUrl::UdpIn { .. } | LinkUrl::UdpOut { .. } | LinkUrl::UdpBcast { .. }
        )
    }

    /// `HOST:PORT` for the network forms, `None` for serial.
    pub fn socket_addr_string(&self) -> Option<String> {
        match self {
            LinkUrl::UdpIn { host, port }
            | LinkUrl::UdpOut { host, port }
            | LinkUrl::UdpBcast { host, port }
            | LinkUrl::TcpIn { host, port }
            | LinkUrl::TcpOut { host, port } => Some(format!("{host}:{port}")),
            LinkUrl::Serial { .. } => None,
        }
    }

    /// What the link carries in one direction, bytes/s, where its URL says:
    /// a serial port's baud rate / 10 (8N1: ten bits a byte), given the
    /// device's real name (`device_name`, e.g. a `/dev/serial/by-id/…`
    /// link resolved by the caller). `None` for UDP and TCP, and for USB CDC
    /// devices ([`is_usb_cdc`]), where the baud rate is ignored.
    pub fn serial_bytes_per_s(&self, device_name: &str) -> Option<f64> {
        match self {
            LinkUrl::Serial { baud, .. } if !is_usb_cdc(device_name) => {
                Some(f64::from(*baud) / 10.0)
            }
            _ => None,
        }
    }
}

/// True for a USB CDC-ACM serial device — a flight controller's own USB
/// port (`/dev/ttyACM0` on Linux, `/dev/cu.usbmodem…` / `/dev/tty.usbmodem…`
/// on macOS) — whose speed is USB's whatever baud rate is set; false for
/// UARTs and USB-serial adapters (`/dev/ttyUSB0`, `/dev/ttyAMA0`,
/// `/dev/serial0`, `/dev/ttyTHS1`, `COM3`), which run at the baud rate.
pub fn is_usb_cdc(device_name: &str) -> bool {
    let name = device_name.rsplit('/').next().unwrap_or(device_name);
    name.starts_with("ttyACM") || name.contains("usbmodem")
}

impl fmt::Display for LinkUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkUrl::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
            _ => {
                // Network forms always have an address string.
                let addr = self.socket_addr_string().unwrap_or_default();
                write!(f, "{}:{addr}", self.scheme())
            }
        }
    }
}

impl FromStr for LinkUrl {
    type Err = UrlError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| UrlError::MissingScheme(s.to_string()))?;
        match scheme {
            "udpin" => {
                let (host, port) = parse_host_port(rest)?;
                Ok(LinkUrl::UdpIn { host, port })
            }
            "udpout" => {
                let (host, port) = parse_host_port(rest)?;
                nonzero(port, "udpout")?;
                Ok(LinkUrl::UdpOut { host, port })
            }
            "udpbcast" => {
                let (host, port) = parse_host_port(rest)?;
                nonzero(port, "udpbcast")?;
                Ok(LinkUrl::UdpBcast { host, port })
            }
            "tcpin" => {
                let (host, port) = parse_host_port(rest)?;
                Ok(LinkUrl::TcpIn { host, port })
            }
            "tcpout" => {
                let (host, port) = parse_host_port(rest)?;
                nonzero(port, "tcpout")?;
                Ok(LinkUrl::TcpOut { host, port })
            }
            "serial" => parse_serial(rest),
            other => Err(UrlError::UnknownScheme {
                scheme: other.to_string(),
                hint: match other {
                    "udp" => " (MAVProxy's udp: is udpout: here; to listen use udpin:)",
                    "tcp" => " (MAVProxy's tcp: is tcpout: here; to listen use tcpin:)",
                    "file" => " (replaying files is not a link; use the replay tool)",
                    _ => "",
                },
            }),
        }
    }
}

fn nonzero(port: u16, scheme: &'static str) -> Result<(), UrlError> {
    if port == 0 {
        Err(UrlError::ZeroPort { scheme })
    } else {
        Ok(())
    }
}

fn parse_host_port(rest: &str) -> Result<(String, u16), UrlError> {
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| UrlError::MissingPort(rest.to_string()))?;
    if host.is_empty() {
        return Err(UrlError::EmptyHost(rest.to_string()));
    }
    if let Some(inner) = host.strip_prefix('[') {
        // Bracketed IPv6 literal: `[` … `]`, nothing else inside but hex, `:`, `.` and a zone `%`.
        let ok = inner.strip_suffix(']').is_some_and(|v6| {
            !v6.is_empty()
                && v6
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, ':' | '.' | '%'))
        });
        if !ok {
            return Err(UrlError::InvalidHost(host.to_string()));
        }
    } else if host.contains(':') {
        return Err(UrlError::UnbracketedIpv6(rest.to_string()));
    } else if !host
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'))
    {
        return Err(UrlError::InvalidHost(host.to_string()));
    }
    let port: u16 = port
        .parse()
        .map_err(|_| UrlError::InvalidPort(port.to_string()))?;
    Ok((host.to_string(), port))
}

fn parse_serial(rest: &str) -> Result<LinkUrl, UrlError> {
    // The baud rate is after the *last* colon: device paths such as
    // /dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0 contain colons.
    let Some((device, baud)) = rest.rsplit_once(':') else {
        if rest.is_empty() {
            return Err(UrlError::EmptyDevice);
        }
        return Err(UrlError::MissingBaud(rest.to_string()));
    };
    if device.is_empty() {
        return Err(UrlError::EmptyDevice);
    }
    if baud.is_empty() {
        return Err(UrlError::MissingBaud(device.to_string()));
    }
    if !baud.chars().all(|c| c.is_ascii_digit()) {
        // `serial:/dev/serial/by-path/pci-0000:00:14.0` (no baud) lands here
        // too: the tail after the last colon is not a number.
        return Err(UrlError::InvalidBaud(baud.to_string()));
    }
    match baud.parse::<u32>() {
        Ok(b) if b > 0 => Ok(LinkUrl::Serial {
            device: device.to_string(),
            baud: b,
        }),
        _ => Err(UrlError::InvalidBaud(baud.to_string())),
    }
}

impl Serialize for LinkUrl {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for LinkUrl {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = String::deserialize(deserializer)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p(s: &str) -> Result<LinkUrl, UrlError> {
        s.parse()
    }

    #[test]
    fn a_uart_carries_a_tenth_of_its_baud_rate_and_usb_is_not_limited() {
        let u = p("serial:/dev/ttyUSB0:57600").expect("valid");
        assert_eq!(u.serial_bytes_per_s("/dev/ttyUSB0"), Some(5760.0));
        assert_eq!(u.serial_bytes_per_s("/dev/ttyAMA0"), Some(5760.0));
        assert_eq!(u.serial_bytes_per_s("COM3"), Some(5760.0));
        // A by-id link resolved to the flight controller's own USB port.
        assert_eq!(u.serial_bytes_per_s("/dev/ttyACM0"), None);
        assert_eq!(u.serial_bytes_per_s("/dev/cu.usbmodem01"), None);
        let udp = p("udpin:0.0.0.0:14540").expect("valid");
        assert_eq!(udp.serial_bytes_per_s("/dev/ttyUSB0"), None);
    }

    #[test]
    fn parses_every_scheme() {
        assert_eq!(
            p("udpin:0.0.0.0:14550"),
            Ok(LinkUrl::UdpIn {
                host: "0.0.0.0".into(),
                port: 14550
            })
        );
        assert_eq!(
            p("udpout:127.0.0.1:14550"),
            Ok(LinkUrl::UdpOut {
                host: "127.0.0.1".into(),
                port: 14550
            })
        );
        assert_eq!(
            p("udpbcast:192.168.1.255:14550"),
            Ok(LinkUrl::UdpBcast {
                host: "192.168.1.255".into(),
                port: 14550
            })
        );
        assert_eq!(
            p("tcpin:0.0.0.0:5760"),
            Ok(LinkUrl::TcpIn {
                host: "0.0.0.0".into(),
                port: 5760
            })
        );
        assert_eq!(
            p("tcpout:localhost:5760"),
            Ok(LinkUrl::TcpOut {
                host: "localhost".into(),
                port: 5760
            })
        );
        assert_eq!(
            p("serial:/dev/ttyACM0:921600"),
            Ok(LinkUrl::Serial {
                device: "/dev/ttyACM0".into(),
                baud: 921600
            })
        );
        assert_eq!(
            p("serial:COM3:57600"),
            Ok(LinkUrl::Serial {
                device: "COM3".into(),
                baud: 57600
            })
        );
        assert_eq!(
            p("udpin:[::]:14550"),
            Ok(LinkUrl::UdpIn {
                host: "[::]".into(),
                port: 14550
            })
        );
        // Colons inside a device path: the baud is after the last one.
        assert_eq!(
            p("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0:115200"),
            Ok(LinkUrl::Serial {
                device: "/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0".into(),
                baud: 115200
            })
        );
        // Port 0 is fine for servers.
        assert!(p("tcpin:127.0.0.1:0").is_ok());
        assert!(p("udpin:127.0.0.1:0").is_ok());
    }

    #[test]
    fn display_is_canonical() {
        for s in [
            "udpin:0.0.0.0:14550",
            "udpout:127.0.0.1:14550",
            "udpbcast:10.0.0.255:14550",
            "tcpin:[::1]:5760",
            "tcpout:sitl.local:5760",
            "serial:/dev/ttyACM0:921600",
            "serial:COM3:57600",
        ] {
            assert_eq!(p(s).map(|u| u.to_string()), Ok(s.to_string()));
        }
        // Surrounding whitespace is not part of the URL.
        assert_eq!(
            p("  udpin:0.0.0.0:14550\n").map(|u| u.to_string()),
            Ok("udpin:0.0.0.0:14550".into())
        );
    }

    #[test]
    fn errors_say_what_to_fix() {
        let msg = |s: &str| p(s).err().map(|e| e.to_string()).unwrap_or_default();
        assert_eq!(
            msg("udp:127.0.0.1:14550"),
            "unknown scheme 'udp'; use udpin:, udpout:, udpbcast:, tcpin:, tcpout: or serial: \
             (MAVProxy's udp: is udpout: here; to listen use udpin:)"
        );
        assert!(msg("bogus:1:2").starts_with("unknown scheme 'bogus'; use udpin:"));
        assert_eq!(
            msg("udpin:0.0.0.0:x"),
            "port 'x' is not a number in 0–65535"
        );
        assert_eq!(
            msg("udpin:0.0.0.0:70000"),
            "port '70000' is not a number in 0–65535"
        );
        assert!(msg("udpin:0.0.0.0").contains("has no port"));
        assert!(msg("udpin::14550").contains("host"));
        assert!(msg("tcpout:::1:5760").contains("needs brackets"));
        assert!(msg("tcpout:127.0.0.1:0").contains("other than 0"));
        assert!(msg("udpin:my host:14550").contains("not allowed"));
        assert!(msg("serial:/dev/ttyACM0").contains("has no baud rate"));
        assert!(msg("serial:/dev/ttyACM0:").contains("has no baud rate"));
        assert!(msg("serial:/dev/ttyACM0:fast").contains("baud rate 'fast'"));
        assert!(msg("serial:/dev/ttyACM0:0").contains("baud rate '0'"));
        assert!(msg("serial::57600").contains("device name is empty"));
        assert!(msg("/dev/ttyACM0").contains("no scheme"));
    }

    #[test]
    fn deserialises_from_the_string_form() {
        use serde::de::value::{Error, StrDeserializer};
        let url = LinkUrl::deserialize(StrDeserializer::<Error>::new("tcpout:127.0.0.1:5760"));
        assert_eq!(
            url.ok(),
            Some(LinkUrl::TcpOut {
                host: "127.0.0.1".into(),
                port: 5760
            })
        );
        let bad = LinkUrl::deserialize(StrDeserializer::<Error>::new("udp:1.2.3.4:5"));
        assert!(bad
            .err()
            .is_some_and(|e| e.to_string().contains("unknown scheme 'udp'")));
    }

    fn host() -> impl Strategy<Value = String> {
        prop_oneof![
            "[a-z][a-z0-9-]{0,12}(\\.[a-z][a-z0-9-]{0,8}){0,2}",
            (any::<u8>(), any::<u8>(), any::<u8>(), any::<u8>())
                .prop_map(|(a, b, c, d)| format!("{a}.{b}.{c}.{d}")),
            any::<[u16; 8]>().prop_map(|w| {
                let v6 = std::net::Ipv6Addr::from(w);
                format!("[{v6}]")
            }),
        ]
    }

    fn url() -> impl Strategy<Value = LinkUrl> {
        prop_oneof![
            (host(), any::<u16>()).prop_map(|(host, port)| LinkUrl::UdpIn { host, port }),
            (host(), 1..=u16::MAX).prop_map(|(host, port)| LinkUrl::UdpOut { host, port }),
            (host(), 1..=u16::MAX).prop_map(|(host, port)| LinkUrl::UdpBcast { host, port }),
            (host(), any::<u16>()).prop_map(|(host, port)| LinkUrl::TcpIn { host, port }),
            (host(), 1..=u16::MAX).prop_map(|(host, port)| LinkUrl::TcpOut { host, port }),
            ("(/dev/tty[A-Z]{3,4}[0-9]|COM[0-9]{1,2}|/dev/serial/by-path/pci-0000:00:14\\.0-usb-0:[0-9]:1\\.0)", 1..=4_000_000u32)
                .prop_map(|(device, baud)| LinkUrl::Serial { device, baud }),
        ]
    }

    proptest! {
        /// parse(display(u)) == u for every valid URL.
        #[test]
        fn display_parse_round_trip(u in url()) {
            let s = u.to_string();
            prop_assert_eq!(s.parse::<LinkUrl>(), Ok(u));
        }

        /// Arbitrary text never panics the parser, and whatever parses
        /// displays back to a string that parses to the same value.
        #[test]
        fn arbitrary_text_never_panics(s in "\\PC{0,40}") {
            if let Ok(u) = s.parse::<LinkUrl>() {
                prop_assert_eq!(u.to_string().parse::<LinkUrl>(), Ok(u));
            }
        }
    }
}
