//! The blocking HTTP client of `submit`, `status` and `fetch` (and of the
//! service tests and benches): reqwest on rustls, with ring as rustls's
//! crypto provider.
//!
//! reqwest 0.13 is built with `rustls-no-provider`: its `rustls` feature
//! would compile aws-lc-rs beside the ring that sqlx's TLS to PostgreSQL
//! already uses. A client then needs a process-wide rustls provider (reqwest
//! panics without one), which [`blocking`] installs before every build.

/// A reqwest client builder whose TLS uses ring; configure and build it as
/// usual.
pub fn blocking() -> reqwest::blocking::ClientBuilder {
    if rustls::crypto::CryptoProvider::get_default().is_none() {
        // rustls 0.23.48 deprecates its ring provider (no post-quantum key
        // exchange); it is the provider sqlx's TLS is built with
        // (tls-rustls-ring-webpki), and moving to aws-lc-rs is one decision
        // for both. Err: another thread installed one meanwhile, as good.
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
    }
    reqwest::blocking::Client::builder()
}
