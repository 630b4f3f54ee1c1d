<?xml version="1.0" encoding="UTF-8"?>
<!-- Lane connections. Corridor lane k (0 = rightmost main lane) is lane k of the 5-lane edges and
     lane k+1 of "weave"; weave lane 0 is the auxiliary lane.
     Merge: the on-ramp becomes the auxiliary lane. Diverge: the auxiliary lane continues into
     the off-ramp and has no connection to the main line (exit only, as on US-101); main lane 0
     is also connected to the off-ramp (option lane), which avoids weaving deadlocks. -->
<connections>
    <connection from="on_ramp" to="weave" fromLane="0" toLane="0"/>
    <connection from="sec_in" to="weave" fromLane="0" toLane="1"/>
    <connection from="sec_in" to="weave" fromLane="1" toLane="2"/>
    <connection from="sec_in" to="weave" fromLane="2" toLane="3"/>
    <connection from="sec_in" to="weave" fromLane="3" toLane="4"/>
    <connection from="sec_in" to="weave" fromLane="4" toLane="5"/>

    <connection from="weave" to="off_ramp" fromLane="0" toLane="0"/>
    <connection from="weave" to="off_ramp" fromLane="1" toLane="0"/>
    <connection from="weave" to="sec_out" fromLane="1" toLane="0"/>
    <connection from="weave" to="sec_out" fromLane="2" toLane="1"/>
    <connection from="weave" to="sec_out" fromLane="3" toLane="2"/>
    <connection from="weave" to="sec_out" fromLane="4" toLane="3"/>
    <connection from="weave" to="sec_out" fromLane="5" toLane="4"/>

    <connection from="up" to="sec_in" fromLane="0" toLane="0"/>
    <connection from="up" to="sec_in" fromLane="1" toLane="1"/>
    <connection from="up" to="sec_in" fromLane="2" toLane="2"/>
    <connection from="up" to="sec_in" fromLane="3" toLane="3"/>
    <connection from="up" to="sec_in" fromLane="4" toLane="4"/>
    <connection from="sec_out" to="down" fromLane="0" toLane="0"/>
    <connection from="sec_out" to="down" fromLane="1" toLane="1"/>
    <connection from="sec_out" to="down" fromLane="2" toLane="2"/>
    <connection from="sec_out" to="down" fromLane="3" toLane="3"/>
    <connection from="sec_out" to="down" fromLane="4" toLane="4"/>
</connections>
