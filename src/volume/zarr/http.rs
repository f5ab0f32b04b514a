//! A read-only Zarr store on a web server (`http://` or `https://`): whole GETs for metadata
//! and chunks, `Range` GETs for shard indexes and inner chunks. Every request has a timeout
//! (connect, each read, the whole call); a failed one (connection refused or dropped, a 5xx, a
//! timeout, a body shorter than its `Content-Length`) is retried a bounded number of times
//! with doubling backoff, then reported naming the URL. 404 and 403 mean the key is absent
//! (object stores answer 403 for a missing key without list rights). Requests run on whatever
//! threads call the store: the source reads a box's chunks in parallel.

use std::sync::Arc;
use std::time::Duration;

use super::store::{MAX_VALUE_BYTES, Range, Store};
use crate::error::{Error, Result};

/// The most bytes reserved up front for a body from its `Content-Length`.
const RESERVE_MAX: u64 = 64 << 20;

/// Timeouts and retries of an [`HttpStore`].
#[derive(Clone, Debug, PartialEq)]
pub struct HttpOptions {
    /// The limit for one request, connect to last byte.
    pub timeout: Duration,
    /// Tries after the first.
    pub retries: u32,
    /// The wait before the first retry (doubled for each next).
    pub backoff: Duration,
}

impl Default for HttpOptions {
    fn default() -> Self {
        HttpOptions {
            timeout: Duration::from_secs(20),
            retries: 3,
            backoff: Duration::from_millis(200),
        }
    }
}

/// A web server holding a Zarr hierarchy under one URL.
pub struct HttpStore {
    base: String,
    agent: ureq::Agent,
    options: HttpOptions,
}

/// What one try gave.
enum Try {
    Body(Vec<u8>),
    Missing,
    /// Worth another try (network, 5xx, 429, a short body), with the reason.
    Again(String),
    /// Not worth another try (4xx but 404/403/416, a body over the limit).
    Fail(String),
}

impl HttpStore {
    /// The store at `url` (its trailing slash optional).
    pub fn new(url: &str, options: HttpOptions) -> Self {
        // ring rather than aws-lc: it builds with cc alone (aws-lc wants cmake and minutes on
        // two cores). Its deprecation is about post-quantum key exchange, which a read-only
        // image fetch does not need.
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let tls = ureq::tls::TlsConfig::builder()
            .unversioned_rustls_crypto_provider(provider)
            .build();
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(options.timeout))
            .timeout_connect(Some(options.timeout))
            .timeout_per_read(Some(options.timeout))
            .max_redirects(4)
            .tls_config(tls)
            .build()
            .new_agent();
        HttpStore {
            base: url.trim_end_matches('/').to_string(),
            agent,
            options,
        }
    }

    fn url(&self, key: &str) -> String {
        self.name_of(key)
    }

    fn once(&self, url: &str, range: Option<Range>, max: u64) -> Try {
        let mut req = self.agent.get(url);
        let mut want = None;
        if let Some(r) = range {
            let value = match r {
                Range::At { offset, len } => {
                    want = Some(len);
                    format!("bytes={offset}-{}", offset + len.max(1) - 1)
                }
                Range::Suffix(len) => format!("bytes=-{len}"),
            };
            req = req.header("Range", value);
        }
        let mut resp = match req.call() {
            Ok(r) => r,
            Err(e) => return Try::Again(e.to_string()),
        };
        let status = resp.status().as_u16();
        match status {
            200 | 206 => {}
            404 | 403 | 410 => return Try::Missing,
            416 => return Try::Body(Vec::new()),
            429 | 500..=599 => return Try::Again(format!("HTTP {status}")),
            _ => return Try::Fail(format!("HTTP {status}")),
        }
        let length = resp
            .headers()
            .get("content-length")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        if length.is_some_and(|l| l > max) {
            return Try::Fail(format!("{} bytes, more than {max}", length.unwrap_or(0)));
        }
        // Sized by the announced length (capped: a header does not choose the allocation),
        // so the body is not regrown and copied as it arrives.
        let mut body = Vec::with_capacity(length.unwrap_or(0).min(max).min(RESERVE_MAX) as usize);
        let read = std::io::Read::read_to_end(
            &mut resp.body_mut().with_config().limit(max).reader(),
            &mut body,
        );
        if let Err(e) = read {
            return Try::Again(format!("reading the body: {e}"));
        }
        if length.is_some_and(|l| l != body.len() as u64) {
            return Try::Again(format!(
                "body cut short: {} of {} bytes",
                body.len(),
                length.unwrap_or(0)
            ));
        }
        // A server that ignores Range answers 200 with the whole value: cut it here.
        if status == 200
            && let Some(r) = range
        {
            body = match r {
                Range::At { offset, len } => {
                    let start = (offset as usize).min(body.len());
                    let end = (start + len as usize).min(body.len());
                    body[start..end].to_vec()
                }
                Range::Suffix(len) => body[body.len().saturating_sub(len as usize)..].to_vec(),
            };
        }
        if let Some(w) = want
            && (body.len() as u64) > w
        {
            body.truncate(w as usize);
        }
        Try::Body(body)
    }

    fn fetch(&self, key: &str, range: Option<Range>, max: u64) -> Result<Option<Vec<u8>>> {
        let url = self.url(key);
        let mut wait = self.options.backoff;
        let mut last = String::new();
        for attempt in 0..=self.options.retries {
            if attempt > 0 {
                std::thread::sleep(wait);
                wait = wait.saturating_mul(2);
            }
            match self.once(&url, range, max) {
                Try::Body(b) => return Ok(Some(b)),
                Try::Missing => return Ok(None),
                Try::Fail(why) => return Err(Error::volume(&url, why)),
                Try::Again(why) => last = why,
            }
        }
        Err(Error::volume(
            &url,
            format!(
                "{last} (gave up after {} tries, timeout {:?} each)",
                self.options.retries + 1,
                self.options.timeout
            ),
        ))
    }
}

impl Store for HttpStore {
    fn root(&self) -> &str {
        &self.base
    }

    fn get(&self, key: &str, max: u64) -> Result<Option<Vec<u8>>> {
        self.fetch(key, None, max)
    }

    fn get_range(&self, key: &str, range: Range) -> Result<Option<Vec<u8>>> {
        self.fetch(key, Some(range), MAX_VALUE_BYTES)
    }
}
