-- Running trials' rows in append order. 0001 made `telemetry` a
-- WITHOUT ROWID table clustered on (trial_id, seq), so each ingest round,
-- with a few samples of each of hundreds of running trials, inserted its
-- ~450-byte rows into hundreds of different leaves of that one B-tree and
-- split them every few rows (SQLite advises WITHOUT ROWID only for rows
-- under about 1/20 of a page). Here the rows go to an ordinary rowid table
-- in arrival order, and exactly-once storage moves to the UNIQUE index on
-- (trial_id, seq), whose entries are ~20 bytes: the same queries, the same
-- ON CONFLICT DO NOTHING, a fraction of the pages touched per round
-- (README, "Ingest benchmark"). Sealed trials are in telemetry_blocks
-- (0005) and read from there.
CREATE TABLE telemetry_rows (
    trial_id    INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    seq         INTEGER NOT NULL,
    t           REAL NOT NULL,
    sample      TEXT NOT NULL,                 -- aros_agent::trial::TickRecord as JSON
    UNIQUE (trial_id, seq)
);
INSERT INTO telemetry_rows (trial_id, seq, t, sample) SELECT trial_id, seq, t, sample FROM telemetry ORDER BY trial_id, seq;
DROP TABLE telemetry;
ALTER TABLE telemetry_rows RENAME TO telemetry;
