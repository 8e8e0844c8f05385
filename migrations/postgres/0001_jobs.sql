-- Jobs of the HTTP service (the PostgreSQL twin of sqlite/0001_jobs.sql).
-- `seq` orders them (queue: oldest first; list: newest first); `id` is the
-- public random UUID v4. Integers are BIGINT so that both backends decode
-- to i64.
CREATE TABLE jobs (
    seq BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    -- the job JSON exactly as submitted (validated before insertion)
    job TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,
    stage TEXT,
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    attempts BIGINT NOT NULL DEFAULT 0,
    cancel_requested BIGINT NOT NULL DEFAULT 0,
    error_code TEXT,
    error_message TEXT,
    -- JSON array of validation warnings ({field, message})
    warnings TEXT NOT NULL DEFAULT '[]',
    -- JSON object: the pipeline's timings_s of the successful run
    timings TEXT,
    -- unix milliseconds
    created_at BIGINT NOT NULL,
    started_at BIGINT,
    finished_at BIGINT,
    updated_at BIGINT NOT NULL
);

CREATE INDEX jobs_status_seq ON jobs (status, seq);

-- The result JSON of a succeeded job, byte for byte what `homogenizer run` writes.
CREATE TABLE results (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id),
    result TEXT NOT NULL
);
