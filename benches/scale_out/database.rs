//! Throwaway databases on the PostgreSQL server of `HOMOGENIZER_TEST_POSTGRES`,
//! and what the report may say of its URL.

use std::sync::atomic::{AtomicUsize, Ordering};

use sqlx::migrate::MigrateDatabase;

/// A new database on the PostgreSQL server `server`.
pub async fn fresh_postgres(server: &str, tag: &str) -> String {
    static N: AtomicUsize = AtomicUsize::new(0);
    let name = format!(
        "hz_scale_{tag}_{}_{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    );
    let mut url = url::Url::parse(server).expect("HOMOGENIZER_TEST_POSTGRES is a URL");
    url.set_path(&format!("/{name}"));
    let url = url.to_string();
    sqlx::any::install_default_drivers();
    sqlx::Any::create_database(&url)
        .await
        .unwrap_or_else(|e| panic!("CREATE DATABASE {name}: {e}"));
    url
}

pub async fn drop_postgres(url: &str) {
    if let Err(e) = sqlx::Any::force_drop_database(url).await {
        eprintln!("warning: cannot drop {url}: {e}");
    }
}

/// host:port of a URL (no user or password in the output).
pub fn url_host(server: &str) -> String {
    url::Url::parse(server)
        .ok()
        .map(|u| format!("{}:{}", u.host_str().unwrap_or("?"), u.port().unwrap_or(5432)))
        .unwrap_or_else(|| "?".into())
}

/// The port of the server's URL (PostgreSQL's default 5432 if it has none).
pub fn port(server: &str) -> u16 {
    url::Url::parse(server).ok().and_then(|u| u.port()).unwrap_or(5432)
}
