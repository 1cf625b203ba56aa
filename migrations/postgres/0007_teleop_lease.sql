-- A robot's teleoperation lease: who drives it (an actor's name), since
-- when and when their dashboard last drove it [UNIX s]. NULL: nobody.
ALTER TABLE robots ADD COLUMN driver TEXT;
ALTER TABLE robots ADD COLUMN driver_since DOUBLE PRECISION;
ALTER TABLE robots ADD COLUMN driver_seen DOUBLE PRECISION;
