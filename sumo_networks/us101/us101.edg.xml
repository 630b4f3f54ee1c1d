<?xml version="1.0" encoding="UTF-8"?>
<!-- Main edges: 5 lanes of 3.66 m (6 on "weave": lane 0 is the auxiliary lane), spreadType
     "right": the shape is the left boundary (y = 18.30), lanes spread to its right.
     Ramps: one lane, spreadType "center": the shape is the lane centre line; both ramps have a
     segment parallel to the main road at the auxiliary lane's centre (y = -1.83) where they
     meet it, so the merge and diverge junctions sit exactly at the aux lane's ends.
     Speeds: 29.06 m/s (65 mph) on the freeway, 20 m/s on the ramps. -->
<edges>
    <edge id="up"      from="n_start"   to="n_s0"      priority="10" numLanes="5" speed="29.06" width="3.66" shape="0.00,18.30 500.00,18.30"/>
    <edge id="sec_in"  from="n_s0"      to="n_merge"   priority="10" numLanes="5" speed="29.06" width="3.66" shape="500.00,18.30 652.40,18.30"/>
    <edge id="weave"   from="n_merge"   to="n_diverge" priority="10" numLanes="6" speed="29.06" width="3.66" shape="652.40,18.30 903.90,18.30"/>
    <edge id="sec_out" from="n_diverge" to="n_s640"    priority="10" numLanes="5" speed="29.06" width="3.66" shape="903.90,18.30 1140.00,18.30"/>
    <edge id="down"    from="n_s640"    to="n_end"     priority="10" numLanes="5" speed="29.06" width="3.66" shape="1140.00,18.30 1500.00,18.30"/>
    <edge id="on_ramp" from="n_on"      to="n_merge"   priority="5"  numLanes="1" speed="20.00" width="3.66" spreadType="center"
          shape="352.40,-61.83 502.40,-31.83 572.40,-4.83 602.40,-1.83 652.40,-1.83"/>
    <edge id="off_ramp" from="n_diverge" to="n_off"    priority="5"  numLanes="1" speed="20.00" width="3.66" spreadType="center"
          shape="903.90,-1.83 953.90,-1.83 983.90,-4.83 1053.90,-31.83 1153.90,-61.83"/>
</edges>
