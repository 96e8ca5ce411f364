-- The series a finished job's page plots (api::figures::Figures, JSON); NULL for jobs finished
-- before figures existed.
ALTER TABLE results ADD COLUMN figures_hash TEXT REFERENCES artifacts(hash);
