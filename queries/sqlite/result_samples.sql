SELECT samples FROM results WHERE hash = ?1
