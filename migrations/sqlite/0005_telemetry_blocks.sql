-- Compact telemetry: a sealed trial's rows are rewritten into blocks of up
-- to 1000 consecutive samples (server/src/telemetry/block.rs: columnar,
-- XOR-predicted, deflated, lossless). Rows stay the ingest format, so
-- acks and exactly-once storage are unchanged; the compactor
-- (server/src/telemetry/mod.rs) converts every sealed trial, the existing
-- database's included, at start and after each seal.
CREATE TABLE telemetry_blocks (
    trial_id    INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    first_seq   INTEGER NOT NULL,
    samples     INTEGER NOT NULL CHECK (samples BETWEEN 1 AND 1000),
    bytes       BLOB NOT NULL,
    PRIMARY KEY (trial_id, first_seq)
);

-- 1 once every row of a sealed trial that decodes is in blocks.
ALTER TABLE trials ADD COLUMN compacted INTEGER NOT NULL DEFAULT 0;
CREATE INDEX trials_to_compact ON trials(id) WHERE sealed = 1 AND compacted = 0;
