-- Deleting and expiring captures look up the jobs of a capture, and expiry takes the oldest captures first.
CREATE INDEX job_capture ON job (capture_id, status);
CREATE INDEX capture_created ON capture (created_at);
