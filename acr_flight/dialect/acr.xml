<?xml version="1.0"?>
<!-- The acr-flight MAVLink dialect: the simulator, the bridge and deployed vehicles meet on
     these messages (ids 45000-45099). Regenerate acr.py with `python -m acr_flight.dialect`. -->
<mavlink>
  <include>ardupilotmega.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="ACR_EMBEDDING_KIND">
      <description>Direction of an ACR_LEADER_EMBEDDING chunk on the CommNet leader link.</description>
      <entry value="0" name="ACR_EMBEDDING_TO_LEADER">
        <description>An agent's hidden embedding, sent to the leader.</description>
      </entry>
      <entry value="1" name="ACR_EMBEDDING_MEAN_FROM_LEADER">
        <description>The leader's mean of the other agents' embeddings, sent back to them.</description>
      </entry>
    </enum>
    <enum name="ACR_AGENT_STATE_FLAGS" bitmask="true">
      <description>Flags of ACR_AGENT_STATE.</description>
      <entry value="1" name="ACR_AGENT_OPERATING">
        <description>The agent is flying the mission (alive, not returning).</description>
      </entry>
      <entry value="2" name="ACR_AGENT_RETURNING">
        <description>The agent left the mission (battery reserve, failsafe, its end) and returns home.</description>
      </entry>
      <entry value="4" name="ACR_AGENT_LANDED">
        <description>The agent is on the ground and disarmed: the next in its landing column may descend.</description>
      </entry>
      <entry value="8" name="ACR_AGENT_TAKEN_OVER">
        <description>The pilot in command has the agent's vehicle (a mode its companion did not ask for, a disarm in the air, EMERGENCY): it is out of the mission, its companion sends it nothing, and no other agent waits for it.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="45000" name="ACR_CAMERA_STATUS">
      <description>Current surveillance camera setting of a vehicle; sent at 1 Hz and whenever it changes.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, sim time).</field>
      <field type="float" name="coverage_radius_m" units="m">Ground coverage radius R(q) at this resolution.</field>
      <field type="uint16_t" name="resolution_p">Vertical video resolution in pixels (720, 1080, 2160).</field>
      <field type="uint8_t" name="resolution_index">Index of the resolution in the mission's resolution list.</field>
    </message>
    <message id="45001" name="ACR_USER_DETECTION">
      <description>One ground user inside the camera's coverage circle, as the camera sees it.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, sim time).</field>
      <field type="float" name="x_m" units="m">User position east of the map's south-west corner (with detection noise).</field>
      <field type="float" name="y_m" units="m">User position north of the map's south-west corner (with detection noise).</field>
      <field type="int32_t" name="lat" units="degE7">Latitude of the detected position.</field>
      <field type="int32_t" name="lon" units="degE7">Longitude of the detected position.</field>
      <field type="uint16_t" name="user_id">Index of the user in the world.</field>
      <field type="uint16_t" name="num_detected">Users detected by this vehicle in this detection period.</field>
    </message>
    <message id="45002" name="ACR_USER_BRIEFING">
      <description>Last known position of one user, broadcast by the ground station once per decision step (the paper assumes the agents know them).</description>
      <field type="uint32_t" name="step">Decision step index (t = step * step_s).</field>
      <field type="float" name="x_m" units="m">User position east of the map's south-west corner.</field>
      <field type="float" name="y_m" units="m">User position north of the map's south-west corner.</field>
      <field type="uint16_t" name="user_id">Index of the user.</field>
      <field type="uint16_t" name="num_users">Number of users in the briefing.</field>
    </message>
    <message id="45003" name="ACR_LEADER_EMBEDDING">
      <description>One chunk of a CommNet vector on the leader link. A 64-float vector travels as 2 chunks of 32 exact float32 values (no float16); count gives the valid floats of this chunk.</description>
      <field type="uint32_t" name="step">Decision step the vector belongs to.</field>
      <field type="float[32]" name="values">Vector values, float32, the first count are valid.</field>
      <field type="uint8_t" name="target_system">Receiving vehicle's system id (agent index + 1), 0 = all agents.</field>
      <field type="uint8_t" name="target_component">Receiving component (0 = all).</field>
      <field type="uint8_t" name="sender">Sending agent index.</field>
      <field type="uint8_t" name="layer">CommNet communication layer.</field>
      <field type="uint8_t" name="kind" enum="ACR_EMBEDDING_KIND">Direction of the vector.</field>
      <field type="uint8_t" name="chunk">Chunk index, 0-based.</field>
      <field type="uint8_t" name="num_chunks">Number of chunks of the vector.</field>
      <field type="uint8_t" name="count">Valid floats in values.</field>
    </message>
    <message id="45004" name="ACR_SIM_CONTROL">
      <description>Lockstep clock control: advance the whole simulated world to a sim time. Exactly one of advance_to_us / advance_by_us is non-zero.</description>
      <field type="uint64_t" name="advance_to_us" units="us">Advance until this sim time (0 = unused).</field>
      <field type="uint64_t" name="advance_by_us" units="us">Advance by this much sim time (0 = unused).</field>
      <field type="uint8_t" name="target_system">Target system (any vehicle or the ground station, 0 = any).</field>
    </message>
    <message id="45005" name="ACR_SIM_TIME">
      <description>Sim time reached, sent on every vehicle link after each lockstep advance.</description>
      <field type="uint64_t" name="time_usec" units="us">Current sim time since the world started.</field>
    </message>
    <message id="45006" name="ACR_AGENT_STATE">
      <description>An onboard agent's own state at a decision step, broadcast on the mesh to the other agents (and the ground station), so each companion computer can build the observation the policy was trained on.</description>
      <field type="uint32_t" name="step">Decision step of the mission (1-based) this state opens; 0 while forming up.</field>
      <field type="uint32_t" name="ready_step">While forming up: the first ground-station step (ACR_USER_BRIEFING.step) this agent can fly; the mission starts one step after the latest of all agents.</field>
      <field type="float" name="x_m" units="m">Position east of the map's south-west corner (the agent's current waypoint).</field>
      <field type="float" name="y_m" units="m">Position north of the map's south-west corner.</field>
      <field type="float" name="battery_wh" units="Wh">Usable energy left above the reserve.</field>
      <field type="float" name="e_b_wh" units="Wh">Flight energy of the last step (eq. 4).</field>
      <field type="float" name="e_c_wh" units="Wh">Camera energy of the last step (eq. 5).</field>
      <field type="uint8_t" name="target_system">Receiving vehicle's system id, 0 = all agents.</field>
      <field type="uint8_t" name="target_component">Receiving component (0 = all).</field>
      <field type="uint8_t" name="sender">Sending agent index.</field>
      <field type="uint8_t" name="resolution_index">Index of the camera resolution.</field>
      <field type="uint8_t" name="flags" enum="ACR_AGENT_STATE_FLAGS" display="bitmask">State flags.</field>
      <field type="uint8_t" name="action">Action taken at this step (255 = none yet).</field>
    </message>
    <message id="45007" name="ACR_UAV_BRIEFING">
      <description>A non-agent UAV as the ground station last heard it, once per decision step on every agent's link.</description>
      <field type="uint32_t" name="step">Decision step index (t = step * step_s).</field>
      <field type="float" name="x_m" units="m">Position east of the map's south-west corner.</field>
      <field type="float" name="y_m" units="m">Position north of the map's south-west corner.</field>
      <field type="uint8_t" name="uav_index">Non-agent index k (vehicle index M + k).</field>
      <field type="uint8_t" name="alive">1 while its heartbeat is heard, 0 once it went silent.</field>
      <field type="uint8_t" name="num_uavs">Number of non-agent UAVs in the briefing.</field>
    </message>
  </messages>
</mavlink>
