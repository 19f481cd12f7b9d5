-- A random secret per lease (128 bits, hex): heartbeat, complete and fail must present
-- it with the attempt and the holder's worker id, so no other client can act on a lease.
ALTER TABLE jobs ADD COLUMN lease_secret TEXT;
