kind: single               # one process: the batched env simulates all scenes together
