-- The pipeline settings of the build that submitted the study: their fingerprint
-- (names and default values, as workers announce it) and the defaults as JSON. A study
-- is only resumed, leased or extended by a coordinator of the same fingerprint, so all
-- its jobs are computed with the same defaults; the JSON names what differs. NULL:
-- submitted before these columns existed (not checked).
ALTER TABLE studies ADD COLUMN pipeline_schema TEXT;
ALTER TABLE studies ADD COLUMN pipeline_defaults TEXT;
