INSERT INTO study_points (study_id, idx, kind, axis_values, hash)
VALUES (?1, ?2, ?3, ?4, ?5)
