UPDATE results SET layout = $2, series = '', bytes = $3 WHERE hash = $1 AND layout IS NULL
