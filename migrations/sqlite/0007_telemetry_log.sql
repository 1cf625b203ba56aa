-- Running trials' rows as a log in arrival order, with the per-trial index
-- kept by hand and built about once a second (server/src/telemetry/rows.rs).
--
-- 0006's UNIQUE index on (trial_id, seq) put each sample into the index
-- leaf of its own trial. SQLite writes whole pages to the WAL, so an
-- ingest round with one sample of each of a thousand trials wrote a
-- thousand 4 KiB pages: one page per sample, and at 1000 agents at 25 Hz
-- the link's writer was busy all the time (README, "Ingest benchmark").
-- Here `telemetry` has no per-trial index and no foreign key (its cascade
-- would scan it; rows are deleted with their trial explicitly), and
-- `telemetry_index` maps (trial_id, seq) to a row: every row up to
-- `telemetry_indexed.upto`, and the rows stored ahead of a gap.
CREATE TABLE telemetry_log (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,   -- never reused: the watermark counts on it
    trial_id    INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    t           REAL NOT NULL,
    sample      TEXT NOT NULL                  -- aros_agent::trial::TickRecord as JSON
);
INSERT INTO telemetry_log (trial_id, seq, t, sample) SELECT trial_id, seq, t, sample FROM telemetry ORDER BY trial_id, seq;
DROP TABLE telemetry;
ALTER TABLE telemetry_log RENAME TO telemetry;
CREATE TABLE telemetry_index (
    trial_id    INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    seq         INTEGER NOT NULL,
    row         INTEGER NOT NULL,              -- telemetry.id
    PRIMARY KEY (trial_id, seq)
) WITHOUT ROWID;
INSERT INTO telemetry_index (trial_id, seq, row) SELECT trial_id, seq, id FROM telemetry;
CREATE TABLE telemetry_indexed (upto INTEGER NOT NULL);
INSERT INTO telemetry_indexed (upto) SELECT COALESCE(MAX(id), 0) FROM telemetry;
