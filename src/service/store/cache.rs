//! The fine-model cache in the database: every node reads what any node
//! computed. Keys are content hashes (`pipeline::fine_cache_key`), so an
//! entry never changes once written; the first writer wins. The cache is
//! bounded: after each store, the least recently used entries beyond
//! `max_bytes` (summed over the entries' JSON sizes) are deleted.

use sqlx::Row;

use super::{Store, now_ms};

impl Store {
    /// The entry of `key`, marking it used now.
    pub async fn cache_get(&self, key: &str) -> Result<Option<String>, sqlx::Error> {
        sqlx::query("UPDATE fine_cache SET used_at = $2 WHERE key = $1 RETURNING data")
            .bind(key)
            .bind(now_ms())
            .fetch_optional(&self.pool)
            .await?
            .map(|r| r.try_get("data"))
            .transpose()
    }

    /// Stores an entry (unless one exists), then evicts the least recently
    /// used entries until the rest fit in `max_bytes`. Returns how many were
    /// evicted. An entry larger than the whole bound is not stored.
    pub async fn cache_put(&self, key: &str, data: &str, max_bytes: i64) -> Result<u64, sqlx::Error> {
        if data.len() as i64 > max_bytes {
            return Ok(0);
        }
        let now = now_ms();
        sqlx::query(
            "INSERT INTO fine_cache (key, data, bytes, created_at, used_at) VALUES ($1, $2, $3, $4, $4) \
             ON CONFLICT (key) DO NOTHING",
        )
        .bind(key)
        .bind(data)
        .bind(data.len() as i64)
        .bind(now)
        .execute(&self.pool)
        .await?;
        // newest first, the running total of sizes: what lies beyond the bound goes
        let evicted = sqlx::query(
            "DELETE FROM fine_cache WHERE key IN (SELECT key FROM \
             (SELECT key, SUM(bytes) OVER (ORDER BY used_at DESC, key) AS running FROM fine_cache) AS t \
             WHERE running > $1)",
        )
        .bind(max_bytes)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(evicted)
    }

    /// Entries in the cache.
    pub async fn cache_len(&self) -> Result<i64, sqlx::Error> {
        sqlx::query("SELECT COUNT(*) AS n FROM fine_cache")
            .fetch_one(&self.pool)
            .await?
            .try_get("n")
    }

    /// Whether `key` has an entry (without marking it used).
    pub async fn cache_contains(&self, key: &str) -> Result<bool, sqlx::Error> {
        Ok(sqlx::query("SELECT 1 FROM fine_cache WHERE key = $1")
            .bind(key)
            .fetch_optional(&self.pool)
            .await?
            .is_some())
    }
}
