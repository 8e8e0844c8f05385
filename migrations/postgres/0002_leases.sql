-- Scale-out: a running job is held under a lease its worker renews; the
-- lease token fences every write of the run (a stale holder is refused).
ALTER TABLE jobs ADD COLUMN worker TEXT;
ALTER TABLE jobs ADD COLUMN lease TEXT;
-- unix milliseconds; a running job past it is taken back by any worker
ALTER TABLE jobs ADD COLUMN lease_expires_at BIGINT;

CREATE INDEX jobs_status_lease ON jobs (status, lease_expires_at);

-- Every claim of a job, one row each: which worker ran which attempt, and
-- how the run ended (NULL while it runs).
CREATE TABLE job_runs (
    seq BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    job_id TEXT NOT NULL REFERENCES jobs (id),
    attempt BIGINT NOT NULL,
    worker TEXT NOT NULL,
    lease TEXT NOT NULL UNIQUE,
    started_at BIGINT NOT NULL,
    finished_at BIGINT,
    outcome TEXT CHECK (outcome IN ('succeeded', 'failed', 'cancelled', 'requeued', 'lease_expired'))
);

CREATE INDEX job_runs_job ON job_runs (job_id);

-- The fine-model stages (modes, modal derivatives) by content hash, shared
-- by every worker on this database: pipeline::FineData as JSON. Bounded by
-- --cache-max-mb: the least recently used entries go first.
CREATE TABLE fine_cache (
    key TEXT PRIMARY KEY,
    data TEXT NOT NULL,
    bytes BIGINT NOT NULL,
    created_at BIGINT NOT NULL,
    used_at BIGINT NOT NULL
);

CREATE INDEX fine_cache_used ON fine_cache (used_at);
