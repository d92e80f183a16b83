"""Results of runs: `eha report` from bags (`report`), the seed-style figures (`plots`), the seed's
experiments and their checks (`experiments`), the fault catalogue (`fault_catalogue`) and the start-up
fault figures (`startup_faults`).
"""
