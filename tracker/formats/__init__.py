"""File formats the tracker consumes and produces: read/write only, no network, no global state.

``sensorlogger_push``: the columnar parser of one Sensor Logger HTTP Push body.
"""
