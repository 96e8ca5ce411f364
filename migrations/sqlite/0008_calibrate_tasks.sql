-- A job that calibrates `K*` runs each descent of the calibration as a task of its own (kind
-- 'calibrate', the descent in `calibration_start`: 0 from the starting gains, i from the i-th
-- seeded start of the check) before its prepare task, which joins them. The CHECK on tasks.kind
-- changes, so tasks and leases are rebuilt as in 0003 (copied aside, dropped child first,
-- created again parent first, filled again); leases keep 0005's claim key and its index.
CREATE TABLE tasks_aside AS SELECT * FROM tasks;
CREATE TABLE leases_aside AS SELECT * FROM leases;
DROP TABLE leases;
DROP TABLE tasks;
CREATE TABLE tasks (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id           TEXT NOT NULL REFERENCES jobs(id),
    kind             TEXT NOT NULL CHECK (kind IN ('calibrate', 'prepare', 'prepass', 'reference', 'segment', 'verify', 'robustness')),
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
    finished_ms      INTEGER,
    member           TEXT,                 -- the search of a prepass task; NULL: the job's own
    calibration_start INTEGER              -- the descent of a calibrate task (0: from the starting gains)
);
INSERT INTO tasks (id, job_id, kind, state, priority, segment_json, attempt, failures,
    max_failures, not_before_ms, lease_token, lease_expires_ms, worker_id, checkpoint_hash,
    result_hash, steps_done, steps_total, completions, error, started_ms, finished_ms, member)
SELECT id, job_id, kind, state, priority, segment_json, attempt, failures,
    max_failures, not_before_ms, lease_token, lease_expires_ms, worker_id, checkpoint_hash,
    result_hash, steps_done, steps_total, completions, error, started_ms, finished_ms, member
FROM tasks_aside ORDER BY id;
CREATE INDEX tasks_claimable ON tasks (state, priority DESC, id);
CREATE INDEX tasks_by_job ON tasks (job_id, kind);

CREATE TABLE leases (
    token       TEXT PRIMARY KEY,
    task_id     INTEGER NOT NULL REFERENCES tasks(id),
    attempt     INTEGER NOT NULL,
    worker_id   TEXT NOT NULL,
    state       TEXT NOT NULL CHECK (state IN ('active', 'completed', 'failed', 'expired', 'released', 'cancelled')),
    claimed_ms  INTEGER NOT NULL,
    ended_ms    INTEGER,
    claim_key   TEXT
);
INSERT INTO leases (token, task_id, attempt, worker_id, state, claimed_ms, ended_ms, claim_key)
SELECT token, task_id, attempt, worker_id, state, claimed_ms, ended_ms, claim_key FROM leases_aside;
CREATE INDEX leases_by_claim_key ON leases (worker_id, claim_key) WHERE claim_key IS NOT NULL;
DROP TABLE tasks_aside;
DROP TABLE leases_aside;
