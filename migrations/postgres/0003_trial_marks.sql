-- Each trial's high-water mark (every seq in 0..=high_water is stored) in
-- a narrow table of its own, as on SQLite (migrations/sqlite/0008): the
-- link's writer moves every active trial's mark once per round, and an
-- update of a `trials` row writes a new version of the whole row, with its
-- parameters and configuration.
CREATE TABLE trial_marks (
    trial_id    BIGINT PRIMARY KEY REFERENCES trials(id) ON DELETE CASCADE,
    high_water  BIGINT NOT NULL
);
INSERT INTO trial_marks (trial_id, high_water) SELECT id, high_water FROM trials WHERE high_water IS NOT NULL AND high_water >= 0;
ALTER TABLE trials DROP COLUMN high_water;
