<?xml version="1.0" encoding="UTF-8"?>
<!--
  A procedural walker: runs with no data files (clips from loci_ecs.procedural).
  Parameters are per actor: sim.set_param(actor, "speed", 3.0); activities switch with
  sim.set_activity(actor, "tour"), crossfading by the target activity's fade (ms).
-->
<actor name="walker">
  <params>
    <param name="speed" default="1.4"/>   <!-- m/s: picks the point in the blend space -->
    <param name="rate" default="1"/>      <!-- playback-rate multiplier -->
    <param name="wave" default="0"/>      <!-- 0..1: how much the right arm follows the idle layer -->
    <param name="turn" default="0"/>      <!-- -1 (left) .. 1 (right) -->
  </params>

  <events>
    <event name="breathe" clip="procedural:idle" time="2.0" bone="Spine2" payload="inhale"/>
  </events>

  <define id="locomotion">
    <blendspace param="speed" thresholds="0 1.4 3.5">
      <clip name="procedural:idle"/>
      <clip name="procedural:walk">
        <event name="step" time="0" bone="LeftFoot"/>
      </clip>
      <clip name="procedural:run"/>
    </blendspace>
  </define>

  <activities default="move" fade="250">
    <activity id="move">
      <speed scale="rate"><use ref="locomotion"/></speed>
    </activity>

    <activity id="idle" fade="400">
      <clip name="procedural:idle"/>
    </activity>

    <activity id="wave_walk">
      <mask subtree="RightShoulder" weight="wave">
        <base><use ref="locomotion"/></base>
        <layer><clip name="procedural:idle"/></layer>
      </mask>
    </activity>

    <activity id="steer">
      <blendspace param="turn" thresholds="-1 0 1">
        <clip name="procedural:turn_left"/>
        <clip name="procedural:walk"/>
        <clip name="procedural:turn_right"/>
      </blendspace>
    </activity>

    <activity id="tour" fade="500">
      <sequence loop="true">
        <stage><clip name="procedural:walk" loop="true"/></stage>
        <stage overlap="300"><clip name="procedural:run"/></stage>
        <stage overlap="300"><blend weights="0.5 0.5"><clip name="procedural:idle"/><clip name="procedural:walk"/></blend></stage>
      </sequence>
    </activity>
  </activities>
</actor>
