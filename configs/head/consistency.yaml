# Consistency training head (paper appendix A). Replace a head with: trajectory.head=@configs/head/consistency.yaml
name: consistency
sigma_min: 0.002
sigma_max: 80.0
sigma_data: 0.5
rho: 7.0
s0: 10
s1: 160
noise_sampling: uniform   # the paper's choice; iCT's lognormal is an option
huber: fixed
huber_c: 0.0064
sample_sigmas: []         # one-step sampling
