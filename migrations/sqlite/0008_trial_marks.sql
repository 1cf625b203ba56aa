-- Each trial's high-water mark (every seq in 0..=high_water is stored) in
-- a narrow table of its own, instead of a column of `trials`.
--
-- The link's writer moves the marks of every trial it stored samples of,
-- once per round. A `trials` row carries the trial's parameters and
-- configuration (~200 bytes), so a thousand trials fill ~77 pages, and
-- SQLite logs whole pages: at 1000 agents at 25 Hz the marks alone wrote
-- about as many WAL pages per round as the samples did. Here a mark is a
-- rowid and one integer, and a thousand of them fit in a few pages.
CREATE TABLE trial_marks (
    trial_id    INTEGER PRIMARY KEY REFERENCES trials(id) ON DELETE CASCADE,
    high_water  INTEGER NOT NULL
);
INSERT INTO trial_marks (trial_id, high_water) SELECT id, high_water FROM trials WHERE high_water IS NOT NULL AND high_water >= 0;
ALTER TABLE trials DROP COLUMN high_water;
