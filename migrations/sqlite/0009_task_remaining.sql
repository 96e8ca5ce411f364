-- The remaining seconds a leased task's worker last reported on a heartbeat (NULL: none yet, or
-- the task is not leased) and when, ms since the epoch: the prepare and verify phases' ETA.
ALTER TABLE tasks ADD COLUMN remaining_s REAL;
ALTER TABLE tasks ADD COLUMN remaining_ms INTEGER;
