"""Control at 500 Hz: the filters (online and offline), the observers (DOB, RFOB), the
position/force hybrid controller of one arm, and bilateral control of a leader and a
follower (controllers only; the tick that steps plants is :mod:`efb_pin.episode`)."""
