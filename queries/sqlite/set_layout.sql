UPDATE results SET layout = ?2, series = '' WHERE hash = ?1 AND layout IS NULL
