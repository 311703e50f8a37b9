"""Navigation mathematics on the WGS-84 ellipsoid, in the navigation (NED) frame.

* :mod:`~imusim.nav.earth`: WGS-84 constants, radii, normal gravity, Earth and transport rates;
* :mod:`~imusim.nav.quaternion`: raw quaternion arithmetic for the hot paths;
* :mod:`~imusim.nav.local_frame`: a tangent-plane frame (ENU / FLU) and its exact inverse;
* :mod:`~imusim.nav.geomag`: the WMM2025 magnetic field along a path;
* :mod:`~imusim.nav.inverse`: inverse mechanization, truth to the ideal f_ib^b and w_ib^b;
* :mod:`~imusim.nav.mechanization`: forward mechanization, the reference integrators;
* :mod:`~imusim.nav.naverror`: a solution's errors against the truth, in NED;
* :mod:`~imusim.nav.errorstate`: the seed's error-state model (F, G, Q, Van Loan).
"""
