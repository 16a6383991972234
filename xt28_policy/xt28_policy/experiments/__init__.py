"""The paper's experiments (Sec. VI), reproduced: one module per family, a runner, a report.

* :mod:`.bump` - the 1 m Gaussian bump: slip per wheel, roll, snapshots;
* :mod:`.slopes` - even 18 and 27 deg planes, 40 start headings;
* :mod:`.obstacles` - procedural boulders and the scanned rough patch;
* :mod:`.route` - nine waypoints on the scanned forest route, in one env;
* :mod:`.domain` - friction x bunk load on a typical scanned site;
* :mod:`.runner` (registry, files), :mod:`.report` (docs/RESULTS.md), :mod:`.cli` (``xt28-experiments``).
"""
