-- Running trials' samples as the binary row of server/src/telemetry/row.rs
-- (112 bytes for a robot's record, against about 300 of JSON text). The
-- rows already stored keep their JSON, as bytes: a row that starts with `{`
-- is read as JSON, so a trial running across the upgrade loses nothing.
-- (SQLite's `telemetry.sample` keeps its declared TEXT type: SQLite stores
-- a BLOB as a BLOB whatever the column's affinity, and rebuilding the log
-- would copy every running row for no gain.)
ALTER TABLE telemetry ALTER COLUMN sample TYPE BYTEA USING convert_to(sample, 'UTF8');
