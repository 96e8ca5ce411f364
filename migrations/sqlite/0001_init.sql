-- OGA job server schema. Every state change is one guarded statement in server/src/store.rs.

-- Immutable content-addressed blobs: job specs, prepared trajectories, checkpoints, results.
CREATE TABLE artifacts (
    hash        TEXT PRIMARY KEY,          -- sha256 of body, hex
    media_type  TEXT NOT NULL,
    size        INTEGER NOT NULL,
    body        BLOB NOT NULL,
    created_ms  INTEGER NOT NULL
);

CREATE TABLE jobs (
    id              TEXT PRIMARY KEY,
    name            TEXT,
    submitter       TEXT,
    status          TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    phase           TEXT NOT NULL CHECK (phase IN ('prepare', 'search', 'verify', 'finished')),
    priority        INTEGER NOT NULL DEFAULT 0,
    search_case     TEXT NOT NULL,
    spec_hash       TEXT NOT NULL REFERENCES artifacts(hash),
    prepared_hash   TEXT REFERENCES artifacts(hash),
    idempotency_key TEXT UNIQUE,
    body_hash       TEXT NOT NULL,
    steps_total     INTEGER NOT NULL DEFAULT 0,
    ref_mean_um     REAL,
    oga_mean_um     REAL,
    error           TEXT,
    created_ms      INTEGER NOT NULL,
    updated_ms      INTEGER NOT NULL,
    started_ms      INTEGER,
    finished_ms     INTEGER
);
CREATE INDEX jobs_by_status ON jobs (status, created_ms);

CREATE TABLE tasks (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id           TEXT NOT NULL REFERENCES jobs(id),
    kind             TEXT NOT NULL CHECK (kind IN ('prepare', 'segment', 'verify')),
    state            TEXT NOT NULL CHECK (state IN ('blocked', 'queued', 'leased', 'done', 'failed', 'cancelled')),
    priority         INTEGER NOT NULL DEFAULT 0,
    segment_json     TEXT,                 -- the engine's SegmentSpec for segment tasks
    attempt          INTEGER NOT NULL DEFAULT 0,   -- claims so far; the fencing number
    failures         INTEGER NOT NULL DEFAULT 0,   -- failed or expired attempts
    max_failures     INTEGER NOT NULL,
    not_before_ms    INTEGER NOT NULL DEFAULT 0,   -- retry backoff
    lease_token      TEXT,
    lease_expires_ms INTEGER,
    worker_id        TEXT,
    checkpoint_hash  TEXT REFERENCES artifacts(hash),
    result_hash      TEXT REFERENCES artifacts(hash),
    steps_done       INTEGER NOT NULL DEFAULT 0,
    steps_total      INTEGER NOT NULL DEFAULT 0,
    completions      INTEGER NOT NULL DEFAULT 0,   -- accepted results; must end at 1
    error            TEXT,
    started_ms       INTEGER,
    finished_ms      INTEGER
);
CREATE INDEX tasks_claimable ON tasks (state, priority DESC, id);
CREATE INDEX tasks_by_job ON tasks (job_id, kind);

-- One row per claim: the lease ledger.
CREATE TABLE leases (
    token       TEXT PRIMARY KEY,
    task_id     INTEGER NOT NULL REFERENCES tasks(id),
    attempt     INTEGER NOT NULL,
    worker_id   TEXT NOT NULL,
    state       TEXT NOT NULL CHECK (state IN ('active', 'completed', 'failed', 'expired', 'released', 'cancelled')),
    claimed_ms  INTEGER NOT NULL,
    ended_ms    INTEGER
);

-- The final outcome of a job.
CREATE TABLE results (
    job_id         TEXT PRIMARY KEY REFERENCES jobs(id),
    report_hash    TEXT NOT NULL REFERENCES artifacts(hash),
    schedule_hash  TEXT NOT NULL REFERENCES artifacts(hash),
    created_ms     INTEGER NOT NULL
);

CREATE TABLE workers (
    id            TEXT PRIMARY KEY,
    name          TEXT NOT NULL,
    host          TEXT NOT NULL,
    last_seen_ms  INTEGER NOT NULL,
    current_task  INTEGER
);
