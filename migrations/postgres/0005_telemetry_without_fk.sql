-- Running trials' rows without a foreign key to `trials`. Its check is a
-- trigger per inserted row (a lookup and a key-share lock of the trial's
-- row): 200 000 rows over 1000 trials took 12-14 us a row with it and
-- 7-9 us without (README, "Telemetry ingest at scale", which has the SQL). What the key guarded is kept by the writers instead: the
-- link's writer checks each batch's trial in its write transaction, and a
-- trial is deleted (server/src/api/retention.rs) with its last rows in a
-- write transaction too, serialised with the writer's, so no row can
-- outlive its trial. SQLite's log (0007) has none either.
ALTER TABLE telemetry DROP CONSTRAINT IF EXISTS telemetry_trial_id_fkey;
