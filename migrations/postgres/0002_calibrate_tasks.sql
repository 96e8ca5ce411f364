-- A job that calibrates `K*` runs each descent of the calibration as a task of its own (kind
-- 'calibrate', the descent in `calibration_start`: 0 from the starting gains, i from the i-th
-- seeded start of the check) before its prepare task, which joins them.
ALTER TABLE tasks DROP CONSTRAINT tasks_kind_check;
ALTER TABLE tasks ADD CONSTRAINT tasks_kind_check
    CHECK (kind IN ('calibrate', 'prepare', 'prepass', 'reference', 'segment', 'verify', 'robustness'));
ALTER TABLE tasks ADD COLUMN calibration_start BIGINT;
