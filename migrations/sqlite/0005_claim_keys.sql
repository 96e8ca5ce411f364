-- A claim's key: a worker that never got the answer to a claim sends it again with the same key,
-- and gets the lease that claim granted instead of a second one (the first would expire
-- unattended and count a failure).
ALTER TABLE leases ADD COLUMN claim_key TEXT;
CREATE INDEX leases_by_claim_key ON leases (worker_id, claim_key) WHERE claim_key IS NOT NULL;
