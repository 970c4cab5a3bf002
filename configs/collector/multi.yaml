kind: multi                # torchrl MultiSyncCollector: num_workers processes, each with its own batched env
num_workers: 2
