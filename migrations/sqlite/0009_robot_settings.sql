-- Each robot's own settings (aros_agent::robot_settings::RobotSettings) as
-- a JSON object of the fields changed from their defaults.
ALTER TABLE robots ADD COLUMN settings TEXT NOT NULL DEFAULT '{}';
