backend: csv
mode: disabled
project: torchrl_fluid
