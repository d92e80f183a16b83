"""System identification of the plant model from recordings (`eha identify`, docs/identification.md).

ROS-free core: `data` (sensor samples and applied inputs of a bag on the sample grid), `model` (the compiled
plant model of eha_plant_sim simulated over shooting windows), `fit` (multiple-shooting simulation-error fit
with scipy.optimize.least_squares, standard errors, correlations, identifiability, held-out NRMSE),
`overlay` (the params-file overlay plant_sim and the observer accept), `plots` (measured against simulated).
"""
