backend: wandb
mode: offline              # offline (default: wandb sync later), online, disabled
project: torchrl_fluid
