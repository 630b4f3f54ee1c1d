<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-12T05:10:49.321932+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="/work/wt-world/sumo_networks/us101/us101.nod.xml"/>
        <edge-files value="/work/wt-world/sumo_networks/us101/us101.edg.xml"/>
        <connection-files value="/work/wt-world/sumo_networks/us101/us101.con.xml"/>
    </input>

    <output>
        <output-file value="/work/wt-world/sumo_networks/us101/us101.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

    <report>
        <no-warnings value="false"/>
    </report>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-61.83,1500.00,18.30" origBoundary="0.00,-61.83,1500.00,18.30" projParameter="!"/>

    <edge id=":n_diverge_0" function="internal">
        <lane id=":n_diverge_0_0" index="0" speed="24.53" length="3.87" width="3.66" shape="902.40,-1.83 905.40,-1.83"/>
        <lane id=":n_diverge_0_1" index="1" speed="24.53" length="3.87" width="3.66" shape="902.40,1.83 905.40,-1.83"/>
    </edge>
    <edge id=":n_diverge_2" function="internal">
        <lane id=":n_diverge_2_0" index="0" speed="29.06" length="3.00" width="3.66" shape="902.40,1.83 905.40,1.83"/>
        <lane id=":n_diverge_2_1" index="1" speed="29.06" length="3.00" width="3.66" shape="902.40,5.49 905.40,5.49"/>
        <lane id=":n_diverge_2_2" index="2" speed="29.06" length="3.00" width="3.66" shape="902.40,9.15 905.40,9.15"/>
        <lane id=":n_diverge_2_3" index="3" speed="29.06" length="3.00" width="3.66" shape="902.40,12.81 905.40,12.81"/>
        <lane id=":n_diverge_2_4" index="4" speed="29.06" length="3.00" width="3.66" shape="902.40,16.47 905.40,16.47"/>
    </edge>
    <edge id=":n_merge_0" function="internal">
        <lane id=":n_merge_0_0" index="0" speed="29.06" length="3.00" width="3.66" shape="650.90,1.83 653.90,1.83"/>
        <lane id=":n_merge_0_1" index="1" speed="29.06" length="3.00" width="3.66" shape="650.90,5.49 653.90,5.49"/>
        <lane id=":n_merge_0_2" index="2" speed="29.06" length="3.00" width="3.66" shape="650.90,9.15 653.90,9.15"/>
        <lane id=":n_merge_0_3" index="3" speed="29.06" length="3.00" width="3.66" shape="650.90,12.81 653.90,12.81"/>
        <lane id=":n_merge_0_4" index="4" speed="29.06" length="3.00" width="3.66" shape="650.90,16.47 653.90,16.47"/>
    </edge>
    <edge id=":n_merge_5" function="internal">
        <lane id=":n_merge_5_0" index="0" speed="24.53" length="3.00" width="3.66" shape="650.90,-1.83 653.90,-1.83"/>
    </edge>
    <edge id=":n_s0_0" function="internal">
        <lane id=":n_s0_0_0" index="0" speed="29.06" length="0.10" width="3.66" shape="500.00,1.83 500.00,1.83"/>
        <lane id=":n_s0_0_1" index="1" speed="29.06" length="0.10" width="3.66" shape="500.00,5.49 500.00,5.49"/>
        <lane id=":n_s0_0_2" index="2" speed="29.06" length="0.10" width="3.66" shape="500.00,9.15 500.00,9.15"/>
        <lane id=":n_s0_0_3" index="3" speed="29.06" length="0.10" width="3.66" shape="500.00,12.81 500.00,12.81"/>
        <lane id=":n_s0_0_4" index="4" speed="29.06" length="0.10" width="3.66" shape="500.00,16.47 500.00,16.47"/>
    </edge>
    <edge id=":n_s640_0" function="internal">
        <lane id=":n_s640_0_0" index="0" speed="29.06" length="0.10" width="3.66" shape="1140.00,1.83 1140.00,1.83"/>
        <lane id=":n_s640_0_1" index="1" speed="29.06" length="0.10" width="3.66" shape="1140.00,5.49 1140.00,5.49"/>
        <lane id=":n_s640_0_2" index="2" speed="29.06" length="0.10" width="3.66" shape="1140.00,9.15 1140.00,9.15"/>
        <lane id=":n_s640_0_3" index="3" speed="29.06" length="0.10" width="3.66" shape="1140.00,12.81 1140.00,12.81"/>
        <lane id=":n_s640_0_4" index="4" speed="29.06" length="0.10" width="3.66" shape="1140.00,16.47 1140.00,16.47"/>
    </edge>

    <edge id="down" from="n_s640" to="n_end" priority="10">
        <lane id="down_0" index="0" speed="29.06" length="360.00" width="3.66" shape="1140.00,1.83 1500.00,1.83"/>
        <lane id="down_1" index="1" speed="29.06" length="360.00" width="3.66" shape="1140.00,5.49 1500.00,5.49"/>
        <lane id="down_2" index="2" speed="29.06" length="360.00" width="3.66" shape="1140.00,9.15 1500.00,9.15"/>
        <lane id="down_3" index="3" speed="29.06" length="360.00" width="3.66" shape="1140.00,12.81 1500.00,12.81"/>
        <lane id="down_4" index="4" speed="29.06" length="360.00" width="3.66" shape="1140.00,16.47 1500.00,16.47"/>
    </edge>
    <edge id="off_ramp" from="n_diverge" to="n_off" priority="5" spreadType="center" shape="903.90,-1.83 953.90,-1.83 983.90,-4.83 1053.90,-31.83 1153.90,-61.83">
        <lane id="off_ramp_0" index="0" speed="20.00" length="258.08" width="3.66" shape="905.40,-1.83 953.90,-1.83 983.90,-4.83 1053.90,-31.83 1153.90,-61.83"/>
    </edge>
    <edge id="on_ramp" from="n_on" to="n_merge" priority="5" spreadType="center" shape="352.40,-61.83 502.40,-31.83 572.40,-4.83 602.40,-1.83 652.40,-1.83">
        <lane id="on_ramp_0" index="0" speed="20.00" length="306.65" width="3.66" shape="352.40,-61.83 502.40,-31.83 572.40,-4.83 602.40,-1.83 650.90,-1.83"/>
    </edge>
    <edge id="sec_in" from="n_s0" to="n_merge" priority="10">
        <lane id="sec_in_0" index="0" speed="29.06" length="150.90" width="3.66" shape="500.00,1.83 650.90,1.83"/>
        <lane id="sec_in_1" index="1" speed="29.06" length="150.90" width="3.66" shape="500.00,5.49 650.90,5.49"/>
        <lane id="sec_in_2" index="2" speed="29.06" length="150.90" width="3.66" shape="500.00,9.15 650.90,9.15"/>
        <lane id="sec_in_3" index="3" speed="29.06" length="150.90" width="3.66" shape="500.00,12.81 650.90,12.81"/>
        <lane id="sec_in_4" index="4" speed="29.06" length="150.90" width="3.66" shape="500.00,16.47 650.90,16.47"/>
    </edge>
    <edge id="sec_out" from="n_diverge" to="n_s640" priority="10">
        <lane id="sec_out_0" index="0" speed="29.06" length="234.60" width="3.66" shape="905.40,1.83 1140.00,1.83"/>
        <lane id="sec_out_1" index="1" speed="29.06" length="234.60" width="3.66" shape="905.40,5.49 1140.00,5.49"/>
        <lane id="sec_out_2" index="2" speed="29.06" length="234.60" width="3.66" shape="905.40,9.15 1140.00,9.15"/>
        <lane id="sec_out_3" index="3" speed="29.06" length="234.60" width="3.66" shape="905.40,12.81 1140.00,12.81"/>
        <lane id="sec_out_4" index="4" speed="29.06" length="234.60" width="3.66" shape="905.40,16.47 1140.00,16.47"/>
    </edge>
    <edge id="up" from="n_start" to="n_s0" priority="10">
        <lane id="up_0" index="0" speed="29.06" length="500.00" width="3.66" shape="0.00,1.83 500.00,1.83"/>
        <lane id="up_1" index="1" speed="29.06" length="500.00" width="3.66" shape="0.00,5.49 500.00,5.49"/>
        <lane id="up_2" index="2" speed="29.06" length="500.00" width="3.66" shape="0.00,9.15 500.00,9.15"/>
        <lane id="up_3" index="3" speed="29.06" length="500.00" width="3.66" shape="0.00,12.81 500.00,12.81"/>
        <lane id="up_4" index="4" speed="29.06" length="500.00" width="3.66" shape="0.00,16.47 500.00,16.47"/>
    </edge>
    <edge id="weave" from="n_merge" to="n_diverge" priority="10">
        <lane id="weave_0" index="0" speed="29.06" length="248.50" width="3.66" acceleration="1" shape="653.90,-1.83 902.40,-1.83"/>
        <lane id="weave_1" index="1" speed="29.06" length="248.50" width="3.66" shape="653.90,1.83 902.40,1.83"/>
        <lane id="weave_2" index="2" speed="29.06" length="248.50" width="3.66" shape="653.90,5.49 902.40,5.49"/>
        <lane id="weave_3" index="3" speed="29.06" length="248.50" width="3.66" shape="653.90,9.15 902.40,9.15"/>
        <lane id="weave_4" index="4" speed="29.06" length="248.50" width="3.66" shape="653.90,12.81 902.40,12.81"/>
        <lane id="weave_5" index="5" speed="29.06" length="248.50" width="3.66" shape="653.90,16.47 902.40,16.47"/>
    </edge>

    <junction id="n_diverge" type="priority" x="903.90" y="18.30" incLanes="weave_0 weave_1 weave_2 weave_3 weave_4 weave_5" intLanes=":n_diverge_0_0 :n_diverge_0_1 :n_diverge_2_0 :n_diverge_2_1 :n_diverge_2_2 :n_diverge_2_3 :n_diverge_2_4" shape="905.40,18.30 905.40,-3.66 902.40,-3.66 902.40,18.30">
        <request index="0" response="0000000" foes="0000010" cont="0"/>
        <request index="1" response="0000001" foes="0000001" cont="0"/>
        <request index="2" response="0000000" foes="0000000" cont="0"/>
        <request index="3" response="0000000" foes="0000000" cont="0"/>
        <request index="4" response="0000000" foes="0000000" cont="0"/>
        <request index="5" response="0000000" foes="0000000" cont="0"/>
        <request index="6" response="0000000" foes="0000000" cont="0"/>
    </junction>
    <junction id="n_end" type="dead_end" x="1500.00" y="18.30" incLanes="down_0 down_1 down_2 down_3 down_4" intLanes="" shape="1500.00,0.00 1500.00,18.30"/>
    <junction id="n_merge" type="priority" x="652.40" y="18.30" incLanes="sec_in_0 sec_in_1 sec_in_2 sec_in_3 sec_in_4 on_ramp_0" intLanes=":n_merge_0_0 :n_merge_0_1 :n_merge_0_2 :n_merge_0_3 :n_merge_0_4 :n_merge_5_0" shape="653.90,18.30 653.90,-3.66 650.90,-3.66 650.90,18.30">
        <request index="0" response="000000" foes="000000" cont="0"/>
        <request index="1" response="000000" foes="000000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="000000" cont="0"/>
        <request index="4" response="000000" foes="000000" cont="0"/>
        <request index="5" response="000000" foes="000000" cont="0"/>
    </junction>
    <junction id="n_off" type="dead_end" x="1153.90" y="-61.83" incLanes="off_ramp_0" intLanes="" shape="1153.37,-63.58 1154.43,-60.08"/>
    <junction id="n_on" type="dead_end" x="352.40" y="-61.83" incLanes="" intLanes="" shape="352.04,-60.04 352.76,-63.62"/>
    <junction id="n_s0" type="priority" x="500.00" y="18.30" incLanes="up_0 up_1 up_2 up_3 up_4" intLanes=":n_s0_0_0 :n_s0_0_1 :n_s0_0_2 :n_s0_0_3 :n_s0_0_4" shape="500.00,18.30 500.00,0.00 500.00,18.30">
        <request index="0" response="00000" foes="00000" cont="0"/>
        <request index="1" response="00000" foes="00000" cont="0"/>
        <request index="2" response="00000" foes="00000" cont="0"/>
        <request index="3" response="00000" foes="00000" cont="0"/>
        <request index="4" response="00000" foes="00000" cont="0"/>
    </junction>
    <junction id="n_s640" type="priority" x="1140.00" y="18.30" incLanes="sec_out_0 sec_out_1 sec_out_2 sec_out_3 sec_out_4" intLanes=":n_s640_0_0 :n_s640_0_1 :n_s640_0_2 :n_s640_0_3 :n_s640_0_4" shape="1140.00,18.30 1140.00,0.00 1140.00,18.30">
        <request index="0" response="00000" foes="00000" cont="0"/>
        <request index="1" response="00000" foes="00000" cont="0"/>
        <request index="2" response="00000" foes="00000" cont="0"/>
        <request index="3" response="00000" foes="00000" cont="0"/>
        <request index="4" response="00000" foes="00000" cont="0"/>
    </junction>
    <junction id="n_start" type="dead_end" x="0.00" y="18.30" incLanes="" intLanes="" shape="0.00,18.30 0.00,0.00"/>

    <connection from="on_ramp" to="weave" fromLane="0" toLane="0" via=":n_merge_5_0" dir="s" state="M"/>
    <connection from="sec_in" to="weave" fromLane="0" toLane="1" via=":n_merge_0_0" dir="s" state="M"/>
    <connection from="sec_in" to="weave" fromLane="1" toLane="2" via=":n_merge_0_1" dir="s" state="M"/>
    <connection from="sec_in" to="weave" fromLane="2" toLane="3" via=":n_merge_0_2" dir="s" state="M"/>
    <connection from="sec_in" to="weave" fromLane="3" toLane="4" via=":n_merge_0_3" dir="s" state="M"/>
    <connection from="sec_in" to="weave" fromLane="4" toLane="5" via=":n_merge_0_4" dir="s" state="M"/>
    <connection from="sec_out" to="down" fromLane="0" toLane="0" via=":n_s640_0_0" dir="s" state="M"/>
    <connection from="sec_out" to="down" fromLane="1" toLane="1" via=":n_s640_0_1" dir="s" state="M"/>
    <connection from="sec_out" to="down" fromLane="2" toLane="2" via=":n_s640_0_2" dir="s" state="M"/>
    <connection from="sec_out" to="down" fromLane="3" toLane="3" via=":n_s640_0_3" dir="s" state="M"/>
    <connection from="sec_out" to="down" fromLane="4" toLane="4" via=":n_s640_0_4" dir="s" state="M"/>
    <connection from="up" to="sec_in" fromLane="0" toLane="0" via=":n_s0_0_0" dir="s" state="M"/>
    <connection from="up" to="sec_in" fromLane="1" toLane="1" via=":n_s0_0_1" dir="s" state="M"/>
    <connection from="up" to="sec_in" fromLane="2" toLane="2" via=":n_s0_0_2" dir="s" state="M"/>
    <connection from="up" to="sec_in" fromLane="3" toLane="3" via=":n_s0_0_3" dir="s" state="M"/>
    <connection from="up" to="sec_in" fromLane="4" toLane="4" via=":n_s0_0_4" dir="s" state="M"/>
    <connection from="weave" to="off_ramp" fromLane="0" toLane="0" via=":n_diverge_0_0" dir="s" state="M"/>
    <connection from="weave" to="off_ramp" fromLane="1" toLane="0" via=":n_diverge_0_1" dir="s" state="m"/>
    <connection from="weave" to="sec_out" fromLane="1" toLane="0" via=":n_diverge_2_0" dir="s" state="M"/>
    <connection from="weave" to="sec_out" fromLane="2" toLane="1" via=":n_diverge_2_1" dir="s" state="M"/>
    <connection from="weave" to="sec_out" fromLane="3" toLane="2" via=":n_diverge_2_2" dir="s" state="M"/>
    <connection from="weave" to="sec_out" fromLane="4" toLane="3" via=":n_diverge_2_3" dir="s" state="M"/>
    <connection from="weave" to="sec_out" fromLane="5" toLane="4" via=":n_diverge_2_4" dir="s" state="M"/>

    <connection from=":n_diverge_0" to="off_ramp" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n_diverge_0" to="off_ramp" fromLane="1" toLane="0" dir="s" state="M"/>
    <connection from=":n_diverge_2" to="sec_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n_diverge_2" to="sec_out" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":n_diverge_2" to="sec_out" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":n_diverge_2" to="sec_out" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":n_diverge_2" to="sec_out" fromLane="4" toLane="4" dir="s" state="M"/>
    <connection from=":n_merge_0" to="weave" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":n_merge_0" to="weave" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":n_merge_0" to="weave" fromLane="2" toLane="3" dir="s" state="M"/>
    <connection from=":n_merge_0" to="weave" fromLane="3" toLane="4" dir="s" state="M"/>
    <connection from=":n_merge_0" to="weave" fromLane="4" toLane="5" dir="s" state="M"/>
    <connection from=":n_merge_5" to="weave" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n_s0_0" to="sec_in" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n_s0_0" to="sec_in" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":n_s0_0" to="sec_in" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":n_s0_0" to="sec_in" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":n_s0_0" to="sec_in" fromLane="4" toLane="4" dir="s" state="M"/>
    <connection from=":n_s640_0" to="down" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n_s640_0" to="down" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":n_s640_0" to="down" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":n_s640_0" to="down" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":n_s640_0" to="down" fromLane="4" toLane="4" dir="s" state="M"/>

</net>
