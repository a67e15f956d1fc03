"""The optimisers and their schedules: the multi-view fit (BioMTBee), the point-cloud fit
(cattle), splat tracking (GHOST), and the Adam loop they share. They fit the data and
forward passes of ``animrecon.models`` with the energies of ``animrecon.core.losses``."""
