"""Report pictures, one module per stage: a stage computes and writes its artifacts, these draw them (matplotlib, through animrecon.plots)."""
