//! Where webhooks may go (server-side request forgery): https URLs whose every address is public, unless
//! the server's allow-list names the network; http only to loopback, when the server allows it for tests.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::str::FromStr;
use std::sync::Arc;

use url::{Host, Url};

/// Longest webhook URL accepted.
pub const MAX_URL: usize = 2048;

/// A network of the allow-list, `ADDR/PREFIX` (a bare address is the one address).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Net {
    addr: IpAddr,
    prefix: u32,
}

impl FromStr for Net {
    type Err = String;
    fn from_str(s: &str) -> Result<Net, String> {
        let (addr, prefix) = s.trim().split_once('/').unwrap_or((s.trim(), ""));
        let addr: IpAddr = addr.parse().map_err(|_| format!("{s:?} is not ADDRESS/PREFIX"))?;
        let bits = if addr.is_ipv4() { 32 } else { 128 };
        let prefix = match prefix {
            "" => bits,
            p => p
                .parse::<u32>()
                .ok()
                .filter(|p| *p <= bits)
                .ok_or_else(|| format!("{s:?}: the prefix must be 0 to {bits}"))?,
        };
        Ok(Net {
            addr: addr.to_canonical(),
            prefix,
        })
    }
}

impl Net {
    pub fn contains(&self, ip: IpAddr) -> bool {
        let masked = |bits: u128, width: u32| {
            let shift = width - self.prefix.min(width);
            if shift >= 128 { 0 } else { bits >> shift }
        };
        match (self.addr, ip.to_canonical()) {
            (IpAddr::V4(a), IpAddr::V4(b)) => {
                masked(u32::from(a).into(), 32) == masked(u32::from(b).into(), 32)
            }
            (IpAddr::V6(a), IpAddr::V6(b)) => masked(u128::from(a), 128) == masked(u128::from(b), 128),
            _ => false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TargetError {
    #[error("the URL is longer than {MAX_URL} bytes")]
    TooLong,
    #[error("not an absolute URL: {0}")]
    Syntax(String),
    #[error("the scheme must be https, not {0}")]
    Scheme(String),
    #[error(
        "http is accepted only to a loopback address (127.0.0.0/8, ::1 or localhost), when the server allows it"
    )]
    HttpNotLoopback,
    #[error("the URL has no host")]
    NoHost,
    #[error("user names and passwords in the URL are not accepted")]
    Credentials,
    #[error("{host} does not resolve")]
    Unresolved { host: String },
    #[error(
        "{host} is {addr}, a {class} address; the server refuses those unless --webhook-allow lists them"
    )]
    Refused {
        host: String,
        addr: IpAddr,
        class: &'static str,
    },
}

/// The class of an address that is not publicly routable, or `None` for a public one.
pub fn private_class(ip: IpAddr) -> Option<&'static str> {
    match ip.to_canonical() {
        IpAddr::V4(v4) => v4_class(v4),
        IpAddr::V6(v6) => v6_class(v6),
    }
}

fn v4_class(ip: Ipv4Addr) -> Option<&'static str> {
    let [a, b, c, _] = ip.octets();
    Some(match (a, b, c) {
        (0, ..) => "this-network",
        (127, ..) => "loopback",
        (10, ..) | (172, 16..=31, _) | (192, 168, _) => "private",
        (169, 254, _) => "link-local",
        (100, 64..=127, _) => "shared (carrier-grade NAT)",
        (192, 0, 0) | (198, 18..=19, _) => "reserved",
        (192, 0, 2) | (198, 51, 100) | (203, 0, 113) => "documentation",
        (224..=239, ..) => "multicast",
        (240..=255, ..) => "reserved",
        _ => return None,
    })
}

fn v6_class(ip: Ipv6Addr) -> Option<&'static str> {
    let s = ip.segments();
    if ip.is_unspecified() {
        return Some("unspecified");
    }
    if ip.is_loopback() {
        return Some("loopback");
    }
    // NAT64 (64:ff9b::/96) reaches the IPv4 address in its last 32 bits.
    if s[..6] == [0x64, 0xff9b, 0, 0, 0, 0] {
        let v4 = Ipv4Addr::from((u32::from(s[6]) << 16) | u32::from(s[7]));
        return v4_class(v4);
    }
    Some(match s[0] {
        0xfc00..=0xfdff => "private",
        0xfe80..=0xfebf => "link-local",
        0xfec0..=0xfeff => "private",
        0xff00..=0xffff => "multicast",
        0x2001 if s[1] == 0x0db8 => "documentation",
        _ => return None,
    })
}

/// What the server lets webhooks reach.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TargetPolicy {
    /// Networks allowed although private, loopback or link-local (`--webhook-allow`).
    pub allow: Vec<Net>,
    /// http:// URLs to loopback hosts (`--webhook-allow-http`, for tests).
    pub allow_http: bool,
}

impl TargetPolicy {
    pub fn check_addr(&self, host: &str, ip: IpAddr) -> Result<(), TargetError> {
        match private_class(ip) {
            Some(class) if !self.allow.iter().any(|n| n.contains(ip)) => Err(TargetError::Refused {
                host: host.to_string(),
                addr: ip.to_canonical(),
                class,
            }),
            _ => Ok(()),
        }
    }

    /// The URL's form and, for an address literal, the address; a name's addresses are checked when it
    /// is resolved for each attempt, so a name that later resolves elsewhere is refused then.
    pub fn check_url(&self, text: &str) -> Result<Url, TargetError> {
        if text.len() > MAX_URL {
            return Err(TargetError::TooLong);
        }
        let url = Url::parse(text).map_err(|e| TargetError::Syntax(e.to_string()))?;
        let http = match url.scheme() {
            "https" => false,
            "http" if self.allow_http => true,
            other => return Err(TargetError::Scheme(other.to_string())),
        };
        if !url.username().is_empty() || url.password().is_some() {
            return Err(TargetError::Credentials);
        }
        let literal = match url.host() {
            None => return Err(TargetError::NoHost),
            Some(Host::Ipv4(v4)) => Some(IpAddr::V4(v4)),
            Some(Host::Ipv6(v6)) => Some(IpAddr::V6(v6)),
            Some(Host::Domain(d)) if http && !d.eq_ignore_ascii_case("localhost") => {
                return Err(TargetError::HttpNotLoopback);
            }
            Some(Host::Domain(_)) => None,
        };
        if let Some(ip) = literal {
            if http && !ip.to_canonical().is_loopback() {
                return Err(TargetError::HttpNotLoopback);
            }
            self.check_addr(&ip.to_string(), ip)?;
        }
        Ok(url)
    }
}

/// The sender's resolver: a name resolves only when every one of its addresses is allowed, and the
/// connection goes to those very addresses, so a second lookup cannot swap in another (DNS rebinding).
pub struct GuardedResolver(pub Arc<TargetPolicy>);

impl reqwest::dns::Resolve for GuardedResolver {
    fn resolve(&self, name: reqwest::dns::Name) -> reqwest::dns::Resolving {
        let policy = self.0.clone();
        let host = name.as_str().to_string();
        Box::pin(async move {
            let addrs: Vec<SocketAddr> = tokio::net::lookup_host((host.as_str(), 0)).await?.collect();
            if addrs.is_empty() {
                return Err(Box::new(TargetError::Unresolved { host }) as _);
            }
            for a in &addrs {
                policy.check_addr(&host, a.ip())?;
            }
            Ok(Box::new(addrs.into_iter()) as reqwest::dns::Addrs)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    #[test]
    fn classes_of_addresses() {
        let cases = [
            ("8.8.8.8", None),
            ("1.1.1.1", None),
            ("172.32.0.1", None),
            ("2606:4700::1111", None),
            ("127.0.0.1", Some("loopback")),
            ("127.255.0.9", Some("loopback")),
            ("10.1.2.3", Some("private")),
            ("172.16.0.1", Some("private")),
            ("172.31.255.255", Some("private")),
            ("192.168.1.1", Some("private")),
            ("169.254.169.254", Some("link-local")),
            ("100.64.0.1", Some("shared (carrier-grade NAT)")),
            ("0.0.0.0", Some("this-network")),
            ("224.0.0.1", Some("multicast")),
            ("255.255.255.255", Some("reserved")),
            ("::", Some("unspecified")),
            ("::1", Some("loopback")),
            ("fe80::1", Some("link-local")),
            ("fd12:3456::1", Some("private")),
            ("ff02::1", Some("multicast")),
            ("2001:db8::1", Some("documentation")),
            ("::ffff:10.0.0.1", Some("private")),
            ("::ffff:127.0.0.1", Some("loopback")),
            ("64:ff9b::a9fe:a9fe", Some("link-local")),
            ("64:ff9b::808:808", None),
        ];
        for (addr, class) in cases {
            assert_eq!(private_class(ip(addr)), class, "{addr}");
        }
    }

    #[test]
    fn allow_list_networks() {
        let n: Net = "127.0.0.0/8".parse().unwrap();
        assert!(n.contains(ip("127.0.0.1")) && n.contains(ip("127.9.9.9")));
        assert!(
            n.contains(ip("::ffff:127.0.0.1")),
            "an IPv4-mapped address is the IPv4 one"
        );
        assert!(!n.contains(ip("128.0.0.1")) && !n.contains(ip("::1")));
        let one: Net = "10.0.0.5".parse().unwrap();
        assert!(one.contains(ip("10.0.0.5")) && !one.contains(ip("10.0.0.6")));
        let v6: Net = "fd00::/8".parse().unwrap();
        assert!(v6.contains(ip("fd12::1")) && !v6.contains(ip("fe80::1")));
        let all: Net = "0.0.0.0/0".parse().unwrap();
        assert!(all.contains(ip("10.0.0.1")));
        assert!("10.0.0.0/33".parse::<Net>().is_err());
        assert!("example.com/8".parse::<Net>().is_err());
    }

    #[test]
    fn urls_by_policy() {
        let strict = TargetPolicy::default();
        assert!(strict.check_url("https://hooks.example.com/recmv?x=1").is_ok());
        assert!(strict.check_url("https://93.184.215.14:8443/h").is_ok());
        let refused = |r: Result<Url, TargetError>| matches!(r, Err(TargetError::Refused { .. }));
        assert!(refused(strict.check_url("https://127.0.0.1/h")));
        assert!(refused(strict.check_url("https://[::1]:9/h")));
        assert!(refused(
            strict.check_url("https://169.254.169.254/latest/meta-data")
        ));
        assert!(refused(strict.check_url("https://[::ffff:192.168.0.1]/")));
        assert_eq!(
            strict.check_url("http://127.0.0.1/h").err(),
            Some(TargetError::Scheme("http".into()))
        );
        assert_eq!(
            strict.check_url("ftp://example.com/").err(),
            Some(TargetError::Scheme("ftp".into()))
        );
        assert_eq!(
            strict.check_url("https://u:p@example.com/").err(),
            Some(TargetError::Credentials)
        );
        assert!(matches!(
            strict.check_url("/relative"),
            Err(TargetError::Syntax(_))
        ));
        let long = format!("https://example.com/{}", "a".repeat(MAX_URL));
        assert_eq!(strict.check_url(&long).err(), Some(TargetError::TooLong));

        let tests = TargetPolicy {
            allow: vec!["127.0.0.0/8".parse().unwrap()],
            allow_http: true,
        };
        assert!(tests.check_url("http://127.0.0.1:8000/h").is_ok());
        assert!(tests.check_url("http://localhost:8000/h").is_ok());
        assert!(tests.check_url("https://127.0.0.1/h").is_ok());
        assert_eq!(
            tests.check_url("http://example.com/").err(),
            Some(TargetError::HttpNotLoopback)
        );
        assert_eq!(
            tests.check_url("http://93.184.215.14/").err(),
            Some(TargetError::HttpNotLoopback)
        );
        assert!(
            refused(tests.check_url("https://10.0.0.1/")),
            "only the listed networks"
        );
    }
}
