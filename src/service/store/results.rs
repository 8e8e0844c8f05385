//! Results in chunks (migration 0003): the worker writes a result as
//! pieces of at most [`RESULT_CHUNK_BYTES`]; a download reads them one at a
//! time ([`Store::result_stream`]), so a client costs the server about one
//! chunk of memory whatever the result's size (the whole result, and a copy
//! of it, before), and no single value meets the backend's limit on one.
//! Results stored before the migration are one value (`chunks = 0`) and are
//! read whole, as before.

use futures_util::Stream;
use sqlx::Row;

use super::Store;

/// Largest piece of a result in one `result_chunks` row, bytes.
pub const RESULT_CHUNK_BYTES: usize = 1 << 20;

/// `text` in consecutive pieces of at most `max` bytes (at least one
/// character each), each cut at a character boundary.
pub fn chunks_of(text: &str, max: usize) -> impl Iterator<Item = &str> {
    let mut rest = text;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let mut end = max.min(rest.len());
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        if end == 0 {
            // `max` is smaller than the first character: take that character
            end = rest.chars().next().map_or(rest.len(), char::len_utf8);
        }
        let (piece, tail) = rest.split_at(end);
        rest = tail;
        Some(piece)
    })
}

/// How a stored result is read: its chunk count (0: one value in
/// `results.result`) and its length in bytes where recorded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StoredResult {
    pub chunks: i64,
    pub bytes: Option<u64>,
}

/// Writes `result` as job `id`'s result inside the caller's transaction;
/// `false` (nothing written) when the job has one already.
pub(super) async fn write_result(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    id: &str,
    result: &str,
) -> Result<bool, sqlx::Error> {
    let pieces: Vec<&str> = chunks_of(result, RESULT_CHUNK_BYTES).collect();
    // never replaces a result
    let inserted = sqlx::query(
        "INSERT INTO results (job_id, result, chunks, bytes) VALUES ($1, '', $2, $3) ON CONFLICT (job_id) DO NOTHING",
    )
    .bind(id)
    .bind(pieces.len() as i64)
    .bind(result.len() as i64)
    .execute(&mut **tx)
    .await?;
    if inserted.rows_affected() == 0 {
        return Ok(false);
    }
    for (seq, piece) in pieces.into_iter().enumerate() {
        sqlx::query("INSERT INTO result_chunks (job_id, seq, data) VALUES ($1, $2, $3)")
            .bind(id)
            .bind(seq as i64)
            .bind(piece)
            .execute(&mut **tx)
            .await?;
    }
    Ok(true)
}

impl Store {
    /// Whether job `id` has a result, and how it is stored.
    pub async fn result_info(&self, id: &str) -> Result<Option<StoredResult>, sqlx::Error> {
        sqlx::query("SELECT chunks, bytes FROM results WHERE job_id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| {
                Ok(StoredResult {
                    chunks: r.try_get("chunks")?,
                    bytes: r.try_get::<Option<i64>, _>("bytes")?.map(|b| b as u64),
                })
            })
            .transpose()
    }

    /// Piece `seq` of job `id`'s result (`seq` 0 of a result stored whole
    /// is all of it).
    async fn result_piece(&self, id: &str, seq: i64, stored: StoredResult) -> Result<String, sqlx::Error> {
        let row = if stored.chunks == 0 {
            sqlx::query("SELECT result AS data FROM results WHERE job_id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
        } else {
            sqlx::query("SELECT data FROM result_chunks WHERE job_id = $1 AND seq = $2")
                .bind(id)
                .bind(seq)
                .fetch_optional(&self.pool)
                .await?
        };
        row.ok_or(sqlx::Error::RowNotFound)?.try_get("data")
    }

    /// Job `id`'s result as its pieces in order, one query each (no
    /// connection is held between them); ends after the first error.
    pub fn result_stream(
        &self,
        id: String,
        stored: StoredResult,
    ) -> impl Stream<Item = Result<String, sqlx::Error>> + Send + 'static {
        let store = self.clone();
        let pieces = stored.chunks.max(1);
        futures_util::stream::unfold(Some(0i64), move |next| {
            let (store, id) = (store.clone(), id.clone());
            async move {
                let seq = next.filter(|&s| s < pieces)?;
                let piece = store.result_piece(&id, seq, stored).await;
                let next = piece.is_ok().then_some(seq + 1);
                Some((piece, next))
            }
        })
    }

    /// Job `id`'s whole result (tests and small results; a download uses
    /// [`Store::result_stream`]).
    pub async fn result(&self, id: &str) -> Result<Option<String>, sqlx::Error> {
        let Some(stored) = self.result_info(id).await? else {
            return Ok(None);
        };
        let mut text = String::with_capacity(stored.bytes.unwrap_or(0) as usize);
        for seq in 0..stored.chunks.max(1) {
            text.push_str(&self.result_piece(id, seq, stored).await?);
        }
        Ok(Some(text))
    }
}

#[cfg(test)]
mod tests {
    use super::chunks_of;

    #[test]
    fn chunks_cut_at_character_boundaries_and_join_to_the_text() {
        let text = "ab\u{3bd}c\u{1f600}d".repeat(5);
        for max in 1..12 {
            let pieces: Vec<&str> = chunks_of(&text, max).collect();
            assert_eq!(pieces.concat(), text, "max {max}");
            for p in &pieces {
                assert!(!p.is_empty());
                assert!(p.len() <= max.max(4), "max {max}: piece {p:?}");
            }
        }
        assert_eq!(chunks_of("", 4).count(), 0);
        assert_eq!(chunks_of("abcdefgh", 4).collect::<Vec<_>>(), ["abcd", "efgh"]);
    }
}
