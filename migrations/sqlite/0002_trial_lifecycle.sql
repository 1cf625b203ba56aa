-- The trial state machine's storage: a per-trial high-water mark (every
-- seq in 0..=high_water is stored), so an acknowledgement costs O(batch)
-- instead of a scan of the trial; and `sealed`, set once the trial's end is
-- settled, after which no telemetry is taken.
ALTER TABLE trials ADD COLUMN high_water INTEGER;
ALTER TABLE trials ADD COLUMN sealed INTEGER NOT NULL DEFAULT 0;

UPDATE trials SET high_water = (
    SELECT MIN(t.seq) FROM telemetry t
    WHERE t.trial_id = trials.id
      AND NOT EXISTS (SELECT 1 FROM telemetry u WHERE u.trial_id = t.trial_id AND u.seq = t.seq + 1)
) WHERE EXISTS (SELECT 1 FROM telemetry z WHERE z.trial_id = trials.id AND z.seq = 0);

UPDATE trials SET sealed = 1 WHERE status IN ('completed', 'failed', 'interrupted')
    OR (status = 'stopped' AND kind = 'simulation');
