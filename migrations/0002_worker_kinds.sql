-- The study kinds a worker declared at registration, comma-separated; '' = any kind.
-- The queue leases a worker only jobs of the kinds it declared.
ALTER TABLE workers ADD COLUMN kinds TEXT NOT NULL DEFAULT '';
