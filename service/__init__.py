"""aural-servo: drive a planar robot base from sound alone, with two microphones.

Data flow (each stage a plain object with a synchronous method; threads only in the pipeline
runner)::

    source -> ring buffer -> GCC-PHAT -> tracker -> control law -> bus -> adapter

Frames and signs used everywhere (Fig. 1 of Magassouba, Bertin, Chaumette, IROS 2015):

* mic frame F_M: origin at the mid-point of the two microphones, x_M along the microphone axis
  pointing at microphone 1, y_M = z x x_M, the "front" half plane (y_M > 0) where the sources lie;
* alpha [rad] in [0, pi]: direction of a source measured from x_M;
* tau [s] = t2 - t1 = A cos(alpha), A = d / c: positive when the source is nearer microphone 1;
* u = (vx, vy, wz): velocity of the mic frame expressed in the mic frame [m/s, m/s, rad/s].
"""

from service.errors import AuralServoError

__version__ = "0.1.0"
__all__ = ["AuralServoError", "__version__"]
