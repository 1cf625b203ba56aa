-- AROS fleet service schema, v1.
-- Times are UNIX seconds (REAL); JSON documents are TEXT.

CREATE TABLE tokens (
    id          INTEGER PRIMARY KEY,
    hash        TEXT NOT NULL UNIQUE,          -- SHA-256 of the token, hex
    role        TEXT NOT NULL CHECK (role IN ('operator', 'robot')),
    robot_id    INTEGER REFERENCES robots(id),
    label       TEXT NOT NULL,
    created_at  REAL NOT NULL
);

CREATE TABLE robots (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE,
    created_at  REAL NOT NULL,
    last_seen   REAL,
    estop       INTEGER NOT NULL DEFAULT 0,
    status      TEXT NOT NULL DEFAULT '{}'      -- last reported live status
);

CREATE TABLE orchards (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL,
    spec        TEXT NOT NULL,                 -- aros_agent::orchard::Orchard as JSON (map frame)
    created_at  REAL NOT NULL
);

CREATE TABLE paths (
    id          INTEGER PRIMARY KEY,
    orchard_id  INTEGER REFERENCES orchards(id),
    name        TEXT NOT NULL,
    source      TEXT NOT NULL CHECK (source IN ('generated', 'uploaded')),
    samples     TEXT NOT NULL,                 -- aros_agent::orchard::Path as JSON
    duration_s  REAL NOT NULL,
    length_m    REAL NOT NULL,
    created_at  REAL NOT NULL
);

CREATE TABLE trials (
    id          INTEGER PRIMARY KEY,
    kind        TEXT NOT NULL CHECK (kind IN ('robot', 'simulation')),
    robot_id    INTEGER REFERENCES robots(id),
    path_id     INTEGER NOT NULL REFERENCES paths(id),
    controller  TEXT NOT NULL,
    params      TEXT NOT NULL,                 -- validated ControllerParams as JSON
    config      TEXT NOT NULL DEFAULT '{}',    -- seed, terrain, plant
    status      TEXT NOT NULL CHECK (status IN ('queued', 'running', 'completed', 'stopped', 'failed', 'interrupted')),
    error       TEXT,
    metrics     TEXT,                          -- aros_agent::metrics::TrialMetrics as JSON
    created_at  REAL NOT NULL,
    started_at  REAL,
    finished_at REAL
);
CREATE INDEX trials_by_status ON trials(status);

-- 25 Hz telemetry; (trial_id, seq) makes every sample stored exactly once.
CREATE TABLE telemetry (
    trial_id    INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    seq         INTEGER NOT NULL,
    t           REAL NOT NULL,
    sample      TEXT NOT NULL,                 -- aros_agent::trial::TickRecord as JSON
    PRIMARY KEY (trial_id, seq)
) WITHOUT ROWID;
