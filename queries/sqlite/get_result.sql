SELECT hash, summary, series, samples FROM results WHERE hash = ?1
