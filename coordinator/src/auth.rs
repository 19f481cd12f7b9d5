//! Who may call what: bearer tokens with two roles, TLS, and the rule that a coordinator
//! reachable from other machines has both.
//!
//! - Tokens. The coordinator's token file (`--token-file`, env `I2S_TOKEN_FILE`) has one
//!   `ROLE TOKEN` per line (`#` comments), ROLE `worker` or `client`. Every call carries
//!   `authorization: Bearer TOKEN`; the interceptor refuses a missing or unknown token
//!   with UNAUTHENTICATED and attaches the token's [`Role`], and each RPC refuses the
//!   other role with PERMISSION_DENIED ([`require`]). Tokens are compared by their
//!   SHA-256 in constant time. Workers and CLI clients read theirs from `I2S_TOKEN_FILE`
//!   (a file holding the token, or one `ROLE TOKEN` line) or `I2S_TOKEN`, never from the
//!   command line, where `ps` would show it (`i2s_worker::auth`).
//! - TLS (rustls). `--tls-cert`/`--tls-key` serve TLS; `--client-ca` also demands a
//!   client certificate signed by that CA from every caller (mTLS).
//! - Exposure. A non-loopback `--listen` is refused unless it has TLS and tokens, or
//!   `--insecure` is given. `run` (loopback only) generates its own tokens.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use sha2::{Digest, Sha256};
use tonic::{Request, Status};

use crate::{Error, Result};

/// What a token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    /// Register, lease, heartbeat, complete, fail, fetch inputs.
    Worker,
    /// Submit, status, watch, cancel.
    Client,
}

impl Role {
    fn parse(s: &str) -> Option<Role> {
        match s {
            "worker" => Some(Role::Worker),
            "client" => Some(Role::Client),
            _ => None,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Worker => "worker",
            Role::Client => "client",
        }
    }
}

/// The tokens a coordinator accepts, by SHA-256.
#[derive(Clone, Default)]
pub struct Tokens {
    by_hash: Arc<BTreeMap<[u8; 32], Role>>,
}

impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tokens({} tokens)", self.by_hash.len())
    }
}

/// Shortest token accepted: 16 bytes (128 bits as hex is 32 characters).
pub const MIN_TOKEN_LEN: usize = 16;

fn digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

impl Tokens {
    /// Tokens from `ROLE TOKEN` pairs.
    pub fn new<'a>(pairs: impl IntoIterator<Item = (Role, &'a str)>) -> Tokens {
        Tokens {
            by_hash: Arc::new(pairs.into_iter().map(|(r, t)| (digest(t), r)).collect()),
        }
    }

    /// Parses a token file's text; `file` names it in errors (which never quote a token).
    pub fn parse(file: &str, text: &str) -> Result<Tokens> {
        let mut pairs = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut f = line.split_whitespace();
            let (role, token) = (f.next().unwrap_or(""), f.next().unwrap_or(""));
            let Some(role) = Role::parse(role) else {
                return Err(Error::BadRequest(format!(
                    "{file}:{}: expected `worker TOKEN` or `client TOKEN`, the role is {role:?}",
                    i + 1
                )));
            };
            if token.len() < MIN_TOKEN_LEN || f.next().is_some() {
                return Err(Error::BadRequest(format!(
                    "{file}:{}: a {} token must be one word of at least {MIN_TOKEN_LEN} characters",
                    i + 1,
                    role.as_str()
                )));
            }
            pairs.push((role, token.to_string()));
        }
        if pairs.is_empty() {
            return Err(Error::BadRequest(format!(
                "{file}: no tokens (lines `worker TOKEN` / `client TOKEN`)"
            )));
        }
        Ok(Tokens::new(pairs.iter().map(|(r, t)| (*r, t.as_str()))))
    }

    /// Reads a token file.
    pub fn load(path: &Path) -> Result<Tokens> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        Tokens::parse(&path.display().to_string(), &text)
    }

    /// A fresh random token per role, for a loopback-only `run`.
    pub fn generate() -> (Tokens, String, String) {
        let w = random_token();
        let c = random_token();
        (
            Tokens::new([(Role::Worker, w.as_str()), (Role::Client, c.as_str())]),
            w,
            c,
        )
    }

    pub fn is_empty(&self) -> bool {
        self.by_hash.is_empty()
    }

    /// The role of a presented token, compared in constant time against every known one.
    pub fn role_of(&self, token: &str) -> Option<Role> {
        let d = digest(token);
        let mut found = None;
        for (h, r) in self.by_hash.iter() {
            let diff = h.iter().zip(d.iter()).fold(0u8, |a, (x, y)| a | (x ^ y));
            if diff == 0 {
                found = Some(*r);
            }
        }
        found
    }
}

/// 128 random bits as hex (the thread RNG is a CSPRNG seeded by the OS).
pub fn random_token() -> String {
    format!("{:032x}", rand::random::<u128>())
}

/// The interceptor's verdict, attached to the request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Caller {
    /// The coordinator has no tokens (a loopback coordinator, or `--insecure`).
    Anyone,
    As(Role),
}

/// The tonic interceptor: checks the bearer token and attaches the [`Caller`].
#[derive(Clone, Debug)]
pub struct Authenticator {
    tokens: Option<Tokens>,
}

impl Authenticator {
    pub fn new(tokens: Option<Tokens>) -> Self {
        Authenticator {
            tokens: tokens.filter(|t| !t.is_empty()),
        }
    }
}

impl tonic::service::Interceptor for Authenticator {
    fn call(&mut self, mut req: Request<()>) -> std::result::Result<Request<()>, Status> {
        let caller = match &self.tokens {
            None => Caller::Anyone,
            Some(tokens) => {
                let header = req
                    .metadata()
                    .get("authorization")
                    .ok_or_else(|| {
                        Status::unauthenticated(
                            "no `authorization: Bearer TOKEN`: this coordinator needs a token \
                             (set I2S_TOKEN_FILE to a file holding your worker or client token)",
                        )
                    })?
                    .to_str()
                    .map_err(|_| Status::unauthenticated("the authorization header is not text"))?;
                let token = header.strip_prefix("Bearer ").ok_or_else(|| {
                    Status::unauthenticated("the authorization header is not `Bearer TOKEN`")
                })?;
                let role = tokens.role_of(token.trim()).ok_or_else(|| {
                    Status::unauthenticated(
                        "unknown token: it is not in the coordinator's token file",
                    )
                })?;
                Caller::As(role)
            }
        };
        req.extensions_mut().insert(caller);
        Ok(req)
    }
}

/// Refuses a caller of the other role (the interceptor already refused unknown ones).
pub fn require<T>(req: &Request<T>, role: Role, rpc: &str) -> std::result::Result<(), Status> {
    match req.extensions().get::<Caller>() {
        Some(Caller::Anyone) => Ok(()),
        Some(Caller::As(r)) if *r == role => Ok(()),
        Some(Caller::As(r)) => Err(Status::permission_denied(format!(
            "{rpc} needs a {} token; this one is a {} token",
            role.as_str(),
            r.as_str()
        ))),
        // Unreachable behind the interceptor; refuse rather than allow.
        None => Err(Status::unauthenticated("request was not authenticated")),
    }
}

/// The server side of TLS: PEM files.
#[derive(Debug, Clone, Default)]
pub struct ServerTls {
    pub cert: PathBuf,
    pub key: PathBuf,
    /// Demand client certificates signed by this CA (mTLS).
    pub client_ca: Option<PathBuf>,
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::Io {
        path: path.display().to_string(),
        source: e,
    })
}

impl ServerTls {
    pub fn config(&self) -> Result<tonic::transport::ServerTlsConfig> {
        let id = tonic::transport::Identity::from_pem(read(&self.cert)?, read(&self.key)?);
        let mut c = tonic::transport::ServerTlsConfig::new().identity(id);
        if let Some(ca) = &self.client_ca {
            c = c
                .client_ca_root(tonic::transport::Certificate::from_pem(read(ca)?))
                .client_auth_optional(false);
        }
        Ok(c)
    }
}

/// How a coordinator is secured.
#[derive(Debug, Clone, Default)]
pub struct Security {
    pub tokens: Option<Tokens>,
    pub tls: Option<ServerTls>,
    /// Serve on a non-loopback address without TLS or tokens anyway.
    pub insecure: bool,
}

impl Security {
    /// Refuses to expose an unprotected coordinator: a `listen` that resolves to a
    /// non-loopback address needs TLS and tokens, unless `insecure`.
    pub fn check_exposure(&self, listen: &str, addrs: &[SocketAddr]) -> Result<()> {
        let Some(open) = addrs.iter().find(|a| !a.ip().is_loopback()) else {
            return Ok(());
        };
        let mut missing = Vec::new();
        if self.tls.is_none() {
            missing.push("TLS (--tls-cert and --tls-key)");
        }
        if self.tokens.as_ref().is_none_or(|t| t.is_empty()) {
            missing.push("tokens (--token-file or I2S_TOKEN_FILE)");
        }
        if missing.is_empty() || self.insecure {
            if !missing.is_empty() {
                tracing::warn!(
                    listen,
                    "serving on {} without {} because of --insecure",
                    open.ip(),
                    missing.join(" and ")
                );
            }
            return Ok(());
        }
        Err(Error::BadRequest(format!(
            "--listen {listen}: refusing to serve on {}, which is not a loopback address, \
             without {}: anyone who reaches the port could submit and cancel studies, read \
             every study's results and download its trials, and forge workers' results. \
             Give both, listen on 127.0.0.1, or pass --insecure on a network you trust.",
            open.ip(),
            missing.join(" and ")
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_files_parse_roles_and_refuse_bad_lines() {
        let t = Tokens::parse(
            "tokens",
            "# fleet\nworker 0123456789abcdef0123\n\nclient fedcba9876543210fedc\n",
        )
        .unwrap();
        assert_eq!(t.role_of("0123456789abcdef0123"), Some(Role::Worker));
        assert_eq!(t.role_of("fedcba9876543210fedc"), Some(Role::Client));
        assert_eq!(t.role_of("0123456789abcdef012"), None);
        let e = Tokens::parse("tokens", "admin 0123456789abcdef0123")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tokens:1") && e.contains("admin"), "{e}");
        let e = Tokens::parse("tokens", "worker short")
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least 16") && !e.contains("short"), "{e}");
        assert!(Tokens::parse("tokens", "# nothing\n").is_err());
    }

    #[test]
    fn exposure_needs_tls_and_tokens_or_insecure() {
        let lan: Vec<SocketAddr> = vec!["10.0.0.5:7070".parse().unwrap()];
        let lo: Vec<SocketAddr> = vec!["127.0.0.1:7070".parse().unwrap()];
        let none = Security::default();
        none.check_exposure("127.0.0.1:7070", &lo).unwrap();
        let e = none
            .check_exposure("0.0.0.0:7070", &lan)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("TLS") && e.contains("tokens") && e.contains("--insecure"),
            "{e}"
        );
        let tokens_only = Security {
            tokens: Some(Tokens::generate().0),
            ..Default::default()
        };
        let e = tokens_only
            .check_exposure("0.0.0.0:7070", &lan)
            .unwrap_err()
            .to_string();
        assert!(e.contains("TLS") && !e.contains("tokens ("), "{e}");
        let insecure = Security {
            insecure: true,
            ..Default::default()
        };
        insecure.check_exposure("0.0.0.0:7070", &lan).unwrap();
    }
}
