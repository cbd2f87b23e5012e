"""The vpcli commands, one module each; ``vpcli.cli`` registers them."""
