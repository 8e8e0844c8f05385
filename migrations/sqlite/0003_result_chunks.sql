-- Results in chunks: a download streams them one row at a time instead of
-- holding the whole result in memory, and no single value meets the
-- backend's limit on one value (SQLite's 1e9 bytes, PostgreSQL's 1 GiB).
-- results.chunks: how many result_chunks rows hold the result (0: the whole
-- result is results.result, as for every result stored before this
-- migration; a chunked one has results.result = ''); results.bytes: its
-- length in bytes (NULL before this migration).
ALTER TABLE results ADD COLUMN chunks INTEGER NOT NULL DEFAULT 0;
ALTER TABLE results ADD COLUMN bytes INTEGER;

-- The result's text in order: seq 0, 1, ..., each piece at most
-- store::RESULT_CHUNK_BYTES bytes and cut at a character boundary.
CREATE TABLE result_chunks (
    job_id TEXT NOT NULL REFERENCES results (job_id),
    seq INTEGER NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);
