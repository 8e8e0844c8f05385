//! The fine-model cache in the database: every node reads what any node
//! computed. Keys are content hashes (`pipeline::fine_cache_key`), so an
//! entry never changes once written; the first writer wins.

use sqlx::Row;

use super::{Store, now_ms};

impl Store {
    pub async fn cache_get(&self, key: &str) -> Result<Option<String>, sqlx::Error> {
        sqlx::query("SELECT data FROM fine_cache WHERE key = $1")
            .bind(key)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| r.try_get("data"))
            .transpose()
    }

    pub async fn cache_put(&self, key: &str, data: &str) -> Result<(), sqlx::Error> {
        sqlx::query("INSERT INTO fine_cache (key, data, created_at) VALUES ($1, $2, $3) ON CONFLICT (key) DO NOTHING")
            .bind(key)
            .bind(data)
            .bind(now_ms())
            .execute(&self.pool)
            .await
            .map(|_| ())
    }

    /// Entries in the cache.
    pub async fn cache_len(&self) -> Result<i64, sqlx::Error> {
        sqlx::query("SELECT COUNT(*) AS n FROM fine_cache")
            .fetch_one(&self.pool)
            .await?
            .try_get("n")
    }
}
