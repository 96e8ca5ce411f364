-- Idempotency keys are scoped to their submitter and stored as `submitter \x1f key`
-- (server/src/store/jobs.rs): keys stored before keep matching the retries of their requests.
UPDATE jobs
SET idempotency_key = COALESCE(submitter, '') || char(31) || idempotency_key
WHERE idempotency_key IS NOT NULL AND instr(idempotency_key, char(31)) = 0;
