"""Offline detector tuning from recordings (`eha tune`): the filter passes and threshold sweeps
(`sweep`), the sweep specification (`spec`), the recommendation tables (`report`) and figures (`plots`).
"""
