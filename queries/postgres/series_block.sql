SELECT data FROM series_blocks WHERE hash = $1 AND chunk = $2 AND col = $3
