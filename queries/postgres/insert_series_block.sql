INSERT INTO series_blocks (hash, chunk, col, data)
VALUES ($1, $2, $3, $4)
ON CONFLICT (hash, chunk, col) DO NOTHING
