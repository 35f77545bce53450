-- One chunk's blocks, columns in order.
SELECT data FROM series_blocks WHERE hash = ?1 AND chunk = ?2 ORDER BY col
