-- Jobs of the HTTP service. `seq` orders them (queue: oldest first; list:
-- newest first); `id` is the public random UUID v4.
CREATE TABLE jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    -- the job JSON exactly as submitted (validated before insertion)
    job TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,
    stage TEXT,
    progress REAL NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    error_code TEXT,
    error_message TEXT,
    -- JSON array of validation warnings ({field, message})
    warnings TEXT NOT NULL DEFAULT '[]',
    -- JSON object: the pipeline's timings_s of the successful run
    timings TEXT,
    -- unix milliseconds
    created_at INTEGER NOT NULL,
    started_at INTEGER,
    finished_at INTEGER,
    updated_at INTEGER NOT NULL
);

CREATE INDEX jobs_status_seq ON jobs (status, seq);

-- The result JSON of a succeeded job, byte for byte what `homogenizer run` writes.
CREATE TABLE results (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id),
    result TEXT NOT NULL
);
