SELECT hash, summary, samples, layout FROM results WHERE hash = ?1
