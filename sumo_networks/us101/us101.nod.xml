<?xml version="1.0" encoding="UTF-8"?>
<!-- US-101 southbound weaving section (NGSIM study area), straight-corridor simplification.
     World frame: x along the corridor, x = s + 500 (s = 0 at the upstream end of the 640 m
     NGSIM study section), y = 0 on the right boundary of the rightmost main lane, positive left.
     Node positions lie on the left boundary of the main carriageway (y = 5 * 3.66 = 18.30). -->
<nodes>
    <node id="n_start"   x="0.00"    y="18.30" type="priority"/> <!-- s = -500: entrance -->
    <node id="n_s0"      x="500.00"  y="18.30" type="priority"/> <!-- s = 0: study section start -->
    <node id="n_merge"   x="652.40"  y="18.30" type="priority"/> <!-- s = 152.4: aux lane begins (Ventura on-ramp) -->
    <node id="n_diverge" x="903.90"  y="18.30" type="priority"/> <!-- s = 403.9: aux lane ends (Cahuenga off-ramp) -->
    <node id="n_s640"    x="1140.00" y="18.30" type="priority"/> <!-- s = 640: study section end -->
    <node id="n_end"     x="1500.00" y="18.30" type="priority"/> <!-- s = 1000: exit of the main line -->
    <node id="n_on"      x="352.40"  y="-61.83" type="priority"/> <!-- on-ramp entrance, 300 m before the merge -->
    <node id="n_off"     x="1153.90" y="-61.83" type="priority"/> <!-- off-ramp end -->
</nodes>
