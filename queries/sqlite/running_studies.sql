SELECT id FROM studies WHERE state = 'running' ORDER BY seq
