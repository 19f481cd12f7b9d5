//! The client side of the coordinator's security ([`i2s_coordinator::auth`] serves it):
//! the bearer token every call carries and the TLS settings of an `https://`
//! coordinator. Workers and CLI clients share it.

use std::path::{Path, PathBuf};

use i2s_proto::coordinator_client::CoordinatorClient;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;
use tonic::{Request, Status};

use crate::{Error, Result};

/// A coordinator client that adds the bearer token to every call.
pub type Client = CoordinatorClient<InterceptedService<Channel, BearerToken>>;

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

/// What a worker or CLI client presents: a token and the TLS settings to reach an
/// `https://` coordinator.
#[derive(Debug, Clone, Default)]
pub struct ClientAuth {
    pub token: Option<String>,
    /// CA certificate (PEM) that signed the coordinator's; system roots if none.
    pub ca: Option<PathBuf>,
    /// Client certificate and key (PEM) for mTLS.
    pub cert: Option<PathBuf>,
    pub key: Option<PathBuf>,
    /// Server name to verify, if not the URL's host.
    pub domain: Option<String>,
}

impl ClientAuth {
    /// From the environment: `I2S_TOKEN_FILE` (or `I2S_TOKEN`), `I2S_TLS_CA`,
    /// `I2S_TLS_CERT`, `I2S_TLS_KEY`, `I2S_TLS_DOMAIN`.
    pub fn from_env() -> Result<ClientAuth> {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let token = match (var("I2S_TOKEN_FILE"), var("I2S_TOKEN")) {
            (Some(f), _) => Some(read_client_token(Path::new(&f))?),
            (None, Some(t)) => Some(t.trim().to_string()),
            (None, None) => None,
        };
        Ok(ClientAuth {
            token,
            ca: var("I2S_TLS_CA").map(PathBuf::from),
            cert: var("I2S_TLS_CERT").map(PathBuf::from),
            key: var("I2S_TLS_KEY").map(PathBuf::from),
            domain: var("I2S_TLS_DOMAIN"),
        })
    }

    /// The endpoint for `url`, with TLS when it is `https://`.
    pub fn endpoint(&self, url: &str) -> Result<tonic::transport::Endpoint> {
        let ep = tonic::transport::Endpoint::from_shared(url.to_string())
            .map_err(|e| Error::Input(format!("coordinator URL {url:?}: {e}")))?;
        if !url.starts_with("https://") {
            if self.cert.is_some() || self.ca.is_some() {
                return Err(Error::Input(format!(
                    "coordinator URL {url:?} is not https:// but TLS files are set (I2S_TLS_CA, \
                     I2S_TLS_CERT): use https://"
                )));
            }
            return Ok(ep);
        }
        let mut tls = tonic::transport::ClientTlsConfig::new();
        match &self.ca {
            Some(ca) => {
                tls = tls.ca_certificate(tonic::transport::Certificate::from_pem(read(ca)?))
            }
            None => tls = tls.with_native_roots(),
        }
        match (&self.cert, &self.key) {
            (Some(c), Some(k)) => {
                tls = tls.identity(tonic::transport::Identity::from_pem(read(c)?, read(k)?))
            }
            (None, None) => {}
            _ => {
                return Err(Error::Input(
                    "a client certificate needs both I2S_TLS_CERT and I2S_TLS_KEY".into(),
                ))
            }
        }
        if let Some(d) = &self.domain {
            tls = tls.domain_name(d.clone());
        }
        ep.tls_config(tls)
            .map_err(|e| Error::Rpc(format!("TLS settings for {url}: {e}")))
    }

    /// The interceptor adding `authorization: Bearer TOKEN` to every call.
    pub fn interceptor(&self) -> Result<BearerToken> {
        let value = match &self.token {
            Some(t) => Some(
                format!("Bearer {t}")
                    .parse()
                    .map_err(|_| Error::Input("the token is not valid header text".into()))?,
            ),
            None => None,
        };
        Ok(BearerToken(value))
    }
}

/// A token file as a client reads it: the token alone, or one `ROLE TOKEN` line.
pub fn read_client_token(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .ok_or_else(|| Error::Input(format!("{}: no token in the file", path.display())))?;
    Ok(line.split_whitespace().last().unwrap_or("").to_string())
}

/// Adds the bearer token, if any, to every outgoing call.
#[derive(Clone, Debug)]
pub struct BearerToken(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

impl tonic::service::Interceptor for BearerToken {
    fn call(&mut self, mut req: Request<()>) -> std::result::Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}
