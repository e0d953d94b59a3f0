//! Who may talk to the labeller: the Host allow-list (against DNS rebinding), the Origin rule
//! (against other sites' pages), and the connection a request came on.

use anyhow::{bail, Result};
use std::collections::{HashMap, HashSet};
use std::net::{IpAddr, SocketAddr};

/// The connection a request came on; the serve loop puts it into every request's extensions.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Conn {
    /// The address the client connected to (one of the machine's when bound to 0.0.0.0).
    pub(crate) local: SocketAddr,
    #[allow(dead_code)]
    pub(crate) remote: SocketAddr,
}

/// An address as a client writes it in a Host header: `a.b.c.d` or `[v6]` (an IPv4 client of
/// a dual-stack socket shows as `::ffff:a.b.c.d`; it wrote `a.b.c.d`).
fn host_of(ip: IpAddr) -> String {
    match ip {
        IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
            Some(v4) => v4.to_string(),
            None => format!("[{v6}]"),
        },
        IpAddr::V4(v4) => v4.to_string(),
    }
}

/// `host:port` of an address, as in a Host header.
fn authority(addr: SocketAddr) -> String {
    format!("{}:{}", host_of(addr.ip()), addr.port())
}

/// True if `entry` (an `--allow-host`) ends in `:PORT`.
fn has_port(entry: &str) -> bool {
    match entry.strip_prefix('[') {
        Some(v6) => v6.contains("]:"),
        None => entry.contains(':'),
    }
}

/// Checks an `--allow-host` entry: a host name or address, with or without `:PORT`; no
/// scheme, path or spaces. Returns it in lower case.
pub fn check_host_name(entry: &str) -> Result<String> {
    let e = entry.trim().to_ascii_lowercase();
    let ok = !e.is_empty()
        && e.len() <= 260
        && e.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-.:[]_".contains(&b))
        && !e.starts_with(':')
        && !e.contains("//");
    if !ok {
        bail!(
            "allowed host `{entry}`: expected a host name or address as a browser writes it in \
             the Host header, e.g. labels.example.org or labels.example.org:8443 (no scheme, \
             no path)"
        );
    }
    Ok(e)
}

/// Checks an operator key given in the options: at least 16 characters that fit in a URL.
pub(crate) fn check_key(key: &str) -> Result<String> {
    let ok = key.len() >= 16
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.~".contains(&b));
    if !ok {
        bail!("the operator key must be at least 16 letters, digits or - _ . ~");
    }
    Ok(key.to_owned())
}

/// Constant-time equality of two secrets.
pub(crate) fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The value of query parameter `name` (the first one), not decoded: the secrets it carries
/// are URL-safe.
pub(crate) fn query_param<'a>(query: Option<&'a str>, name: &str) -> Option<&'a str> {
    query?
        .split('&')
        .find_map(|pair| pair.strip_prefix(name)?.strip_prefix('='))
}

/// The Host values this labeller answers to.
#[derive(Clone, Debug)]
pub(crate) struct Hosts {
    allowed: HashSet<String>,
}

impl Hosts {
    /// The bound address, `localhost`, `127.0.0.1` and `[::1]` with the bound port, and the
    /// configured names (each checked by [`check_host_name`]).
    pub(crate) fn new(bound: SocketAddr, extra: &[String]) -> Result<Hosts> {
        let port = bound.port();
        let mut allowed = HashSet::new();
        let with_port = |allowed: &mut HashSet<String>, name: &str| {
            allowed.insert(format!("{name}:{port}"));
            if port == 80 {
                // A browser leaves out the default port.
                allowed.insert(name.to_owned());
            }
        };
        with_port(&mut allowed, &host_of(bound.ip()));
        for name in ["localhost", "127.0.0.1", "[::1]"] {
            with_port(&mut allowed, name);
        }
        for entry in extra {
            let e = check_host_name(entry)?;
            if !has_port(&e) {
                with_port(&mut allowed, &e);
            }
            allowed.insert(e);
        }
        Ok(Hosts { allowed })
    }

    /// True if a request may name `host` (a Host header's value, or an absolute URI's
    /// authority) on connection `conn`: one of the allowed names, or the very address the
    /// client connected to (a labeller bound to 0.0.0.0, reached by one of the machine's
    /// addresses).
    pub(crate) fn allows(&self, host: &str, conn: Option<&Conn>) -> bool {
        let host = host.trim().to_ascii_lowercase();
        self.allowed.contains(&host) || conn.is_some_and(|c| authority(c.local) == host)
    }

    /// True if `origin` (an Origin header) is a page of this labeller: `http://` or
    /// `https://` (a TLS proxy in front) and an allowed host.
    pub(crate) fn allows_origin(&self, origin: &str, conn: Option<&Conn>) -> bool {
        let o = origin.trim().to_ascii_lowercase();
        let rest = o
            .strip_prefix("http://")
            .or_else(|| o.strip_prefix("https://"));
        rest.is_some_and(|h| !h.is_empty() && !h.contains('/') && self.allows(h, conn))
    }
}

/// Why a request may not act as an annotator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum NotYours {
    /// Another browser holds the name.
    Taken,
    /// Nobody holds it yet: the browser must visit `GET /api/next` first.
    Unclaimed,
    /// The labeller holds as many names as it may.
    Full,
}

/// Which browser holds which annotator name: a random cookie per name, issued by the
/// first `GET /api/next` that names it. In memory only: a restarted labeller issues new
/// cookies (first come, first served again).
pub(crate) struct Annotators {
    by_name: HashMap<String, String>,
    by_cookie: HashMap<String, String>,
    max: usize,
}

impl Annotators {
    pub(crate) fn new(max: usize) -> Annotators {
        Annotators {
            by_name: HashMap::new(),
            by_cookie: HashMap::new(),
            max,
        }
    }

    /// Names bound so far.
    pub(crate) fn len(&self) -> usize {
        self.by_name.len()
    }

    fn holds(&self, name: &str, cookie: Option<&str>) -> bool {
        cookie
            .and_then(|c| self.by_cookie.get(c))
            .is_some_and(|n| n == name)
    }

    /// A visit as `name` with `cookie`: Ok(None) if the cookie holds the name, Ok(Some(new
    /// cookie)) if nobody held it and now this browser does.
    pub(crate) fn claim(
        &mut self,
        name: &str,
        cookie: Option<&str>,
    ) -> Result<Option<String>, NotYours> {
        if self.holds(name, cookie) {
            return Ok(None);
        }
        if self.by_name.contains_key(name) {
            return Err(NotYours::Taken);
        }
        if self.by_name.len() >= self.max {
            return Err(NotYours::Full);
        }
        let fresh = huge_runtime::random_key();
        self.by_name.insert(name.to_owned(), fresh.clone());
        self.by_cookie.insert(fresh.clone(), name.to_owned());
        Ok(Some(fresh))
    }

    /// An answer as `name` with `cookie`: only the browser holding the name may give it.
    pub(crate) fn check(&self, name: &str, cookie: Option<&str>) -> Result<(), NotYours> {
        if self.holds(name, cookie) {
            Ok(())
        } else if self.by_name.contains_key(name) {
            Err(NotYours::Taken)
        } else {
            Err(NotYours::Unclaimed)
        }
    }
}

/// The value of cookie `name` among a request's `Cookie` headers.
pub(crate) fn cookie_value<'a>(headers: &'a axum::http::HeaderMap, name: &str) -> Option<&'a str> {
    headers
        .get_all(axum::http::header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|pair| {
            let (k, v) = pair.trim().split_once('=')?;
            (k.trim() == name).then(|| v.trim().trim_matches('"'))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_labellers_own_addresses_and_the_configured_names_are_allowed() {
        let hosts = Hosts::new(
            "127.0.0.1:8080".parse().unwrap(),
            &["a.example.org".into(), "b.example.org:443".into()],
        )
        .unwrap();
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "[::1]:8080",
            "a.example.org",
            "a.example.org:8080",
            "b.example.org:443",
        ] {
            assert!(hosts.allows(ok, None), "{ok}");
        }
        for no in [
            "127.0.0.1",
            "localhost",
            "b.example.org",
            "a.example.org:1",
            "",
        ] {
            assert!(!hosts.allows(no, None), "{no}");
        }
        assert!(hosts.allows_origin("http://localhost:8080", None));
        assert!(hosts.allows_origin("https://a.example.org", None));
        assert!(!hosts.allows_origin("null", None));
        assert!(!hosts.allows_origin("http://localhost:8080/x", None));
        assert!(!hosts.allows_origin("http://evil.example.com", None));
    }

    #[test]
    fn a_wildcard_bind_answers_to_the_address_the_client_connected_to() {
        let hosts = Hosts::new("0.0.0.0:8080".parse().unwrap(), &[]).unwrap();
        let conn = Conn {
            local: "[::ffff:192.168.1.5]:8080".parse().unwrap(),
            remote: "192.168.1.9:5000".parse().unwrap(),
        };
        assert!(hosts.allows("192.168.1.5:8080", Some(&conn)));
        assert!(!hosts.allows("192.168.1.6:8080", Some(&conn)));
        assert!(!hosts.allows("192.168.1.5:8080", None));
    }
}

#[cfg(test)]
mod annotator_tests {
    use super::*;

    #[test]
    fn a_name_is_held_by_the_first_cookie_and_no_other() {
        let mut a = Annotators::new(2);
        let alice = a.claim("alice", None).unwrap().unwrap();
        assert_eq!(a.claim("alice", Some(&alice)), Ok(None));
        assert_eq!(a.claim("alice", None), Err(NotYours::Taken));
        assert_eq!(a.claim("alice", Some("forged")), Err(NotYours::Taken));
        assert_eq!(a.check("alice", Some(&alice)), Ok(()));
        assert_eq!(a.check("bob", Some(&alice)), Err(NotYours::Unclaimed));
        let bob = a.claim("bob", Some(&alice)).unwrap().unwrap();
        assert_ne!(bob, alice, "a new name gets a cookie of its own");
        assert_eq!(a.check("alice", Some(&bob)), Err(NotYours::Taken));
        assert_eq!(a.claim("carol", None), Err(NotYours::Full));
        assert_eq!(a.len(), 2);
    }
}
