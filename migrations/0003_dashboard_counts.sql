-- Counts the dashboard, `status` and /metrics read instead of counting a study's jobs:
-- kept exact by triggers in the same transaction as every change of a job's state, so
-- no code path of the queue can forget them.

-- Jobs per (study, state).
CREATE TABLE study_state_counts (
    study_id INTEGER NOT NULL REFERENCES studies(id),
    state    TEXT    NOT NULL,
    n        INTEGER NOT NULL,
    PRIMARY KEY (study_id, state)
) WITHOUT ROWID;

INSERT INTO study_state_counts (study_id, state, n)
    SELECT study_id, state, COUNT(*) FROM jobs GROUP BY study_id, state;

CREATE TRIGGER jobs_count_insert AFTER INSERT ON jobs BEGIN
    INSERT INTO study_state_counts (study_id, state, n) VALUES (new.study_id, new.state, 1)
        ON CONFLICT (study_id, state) DO UPDATE SET n = n + 1;
END;

CREATE TRIGGER jobs_count_update AFTER UPDATE OF state ON jobs
    WHEN old.state <> new.state OR old.study_id <> new.study_id BEGIN
    UPDATE study_state_counts SET n = n - 1 WHERE study_id = old.study_id AND state = old.state;
    INSERT INTO study_state_counts (study_id, state, n) VALUES (new.study_id, new.state, 1)
        ON CONFLICT (study_id, state) DO UPDATE SET n = n + 1;
END;

CREATE TRIGGER jobs_count_delete AFTER DELETE ON jobs BEGIN
    UPDATE study_state_counts SET n = n - 1 WHERE study_id = old.study_id AND state = old.state;
END;

-- What each worker did for each study: leases taken, jobs completed, failed attempts
-- (a failure reported by the worker or its lease expiring), and when it last took one.
CREATE TABLE study_workers (
    study_id  INTEGER NOT NULL REFERENCES studies(id),
    worker    TEXT    NOT NULL,
    leases    INTEGER NOT NULL DEFAULT 0,
    done      INTEGER NOT NULL DEFAULT 0,
    failures  INTEGER NOT NULL DEFAULT 0,
    last_at   REAL,
    PRIMARY KEY (study_id, worker)
) WITHOUT ROWID;

INSERT INTO study_workers (study_id, worker, leases, done, failures, last_at)
    SELECT study_id, worker, COUNT(*), SUM(state = 'done'), SUM(failures), MAX(leased_at)
    FROM jobs WHERE worker IS NOT NULL GROUP BY study_id, worker;

CREATE TRIGGER jobs_worker_lease AFTER UPDATE OF state ON jobs
    WHEN new.state = 'leased' AND new.worker IS NOT NULL BEGIN
    INSERT INTO study_workers (study_id, worker, leases, last_at)
        VALUES (new.study_id, new.worker, 1, new.leased_at)
        ON CONFLICT (study_id, worker) DO UPDATE SET leases = leases + 1, last_at = excluded.last_at;
END;

CREATE TRIGGER jobs_worker_done AFTER UPDATE OF state ON jobs
    WHEN new.state = 'done' AND old.state = 'leased' AND new.worker IS NOT NULL BEGIN
    UPDATE study_workers SET done = done + 1 WHERE study_id = new.study_id AND worker = new.worker;
END;

CREATE TRIGGER jobs_worker_failure AFTER UPDATE OF failures ON jobs
    WHEN new.failures > old.failures AND new.worker IS NOT NULL BEGIN
    UPDATE study_workers SET failures = failures + (new.failures - old.failures)
        WHERE study_id = new.study_id AND worker = new.worker;
END;

-- The dashboard's failures grouped by message read only failed jobs.
CREATE INDEX jobs_failed_errors ON jobs(study_id, last_error) WHERE state = 'failed';

-- `status`'s completion rate counts a study's jobs done in the last 30 s: a range of
-- this index, without reading the rows.
CREATE INDEX jobs_done_at ON jobs(study_id, state, finished_at);
