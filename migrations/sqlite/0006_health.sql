-- One row the server writes to find out whether it can write (after a write failed, e.g. on a
-- full disk): /healthz answers 503 until this write succeeds again.
CREATE TABLE health (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    probed_ms INTEGER NOT NULL
);
