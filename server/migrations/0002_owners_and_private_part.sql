-- Each method's upload token (its SHA-256, hex; NULL for a method registered before
-- tokens existed, until the operator issues one).
ALTER TABLE methods ADD COLUMN token_sha256 TEXT;
-- Scores on the private part of the frames, served once the operator publishes them;
-- `results` holds the public part's.
ALTER TABLE submissions ADD COLUMN private_results TEXT;
-- Scores made before the split covered both parts at once: scored again, per part, by
-- the worker at start (the files are kept).
UPDATE submissions SET status = 'queued', results = NULL WHERE status = 'done';
CREATE INDEX IF NOT EXISTS submissions_by_method_time ON submissions (method_id, created);
-- The server's own state that outlives a restart (`private_published`).
CREATE TABLE IF NOT EXISTS server_state (
    name TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
