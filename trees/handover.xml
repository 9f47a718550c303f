<?xml version="1.0" encoding="UTF-8"?>
<!--
  The handover tree, in BehaviorTree.CPP v4 format: it opens in Groot2, and
  trees/loader.py builds it as a py_trees tree (trees/handover.py: create_tree).
  check_tree in trees/loader.py (the CLI's tree check) validates an edited copy.

  How the file maps onto py_trees (trees/registry.py, trees/loader.py):
  * Sequence / Fallback are py_trees memory composites (Sequence / Selector,
    memory=True): like BT.CPP v4's, they resume at the child that was running.
  * RetryUntilSuccessful num_attempts=N is py_trees Retry (num_failures=N: N tries
    in all); Timeout msec=T is py_trees Timeout (duration=T / 1000 s).
  * Every port of a leaf is bound to the blackboard key of its own name, e.g.
    observation="{observation}" (keys: behaviours/common.py KEYS, namespace
    /handover). The leaves cannot remap their keys.
  * $(name) is a value of the session configuration, put in when the tree is loaded:
      $(grounder)             config.resolved_grounder: vlm, geometric or oracle
      $(vlm.attempts)         config.vlm.attempts
      $(vlm.timeout_msec)     config.vlm.timeout, in ms
      $(tree.grasp_attempts)  config.tree.grasp_attempts
      $(tree.pick_attempts)   config.tree.pick_attempts
      $(tree.fetch_attempts)  config.tree.fetch_attempts
      $(tree.serve_attempts)  config.tree.serve_attempts
      $(tree.perceive_attempts) config.tree.perceive_attempts
  * A SwitchN whose variable is $(...) is resolved when the tree is loaded: the child
    of the matching case (else the last child, the default) takes its place, and the
    switch leaves no node behind. Here it picks how the regions are named:
      vlm       NameRegionsVLM: ask the VLM (retried, each question time-bounded),
                and fall back on the geometric grounder
      oracle    NameRegionsOracle: the simulation's ground truth
      default   NameRegionsGeometric: shape only, offline
  * SubTree is replaced by a copy of that BehaviorTree (no node of its own); it needs
    _autoremap="true", as the whole tree shares one blackboard.
-->
<root BTCPP_format="4" main_tree_to_execute="Handover">

  <BehaviorTree ID="Handover">
    <Fallback name="Handover">
      <Sequence name="Deliver handover">
        <!-- a fetch again only after the object slipped out of the fingers in the carry -->
        <RetryUntilSuccessful name="Fetch" num_attempts="$(tree.fetch_attempts)">
          <Sequence name="Pick and carry">
            <MayFetch name="May fetch" carry_drops="{carry_drops}"/>
            <!-- a fresh look after a pick that failed (dropped, missed, object moved) -->
            <RetryUntilSuccessful name="Pick" num_attempts="$(tree.pick_attempts)">
              <Sequence name="Look and pick">
                <Retreat name="Go to observe" retreat="{retreat}"/>
                <!-- an object that fell where the observation pose does not see is looked for there -->
                <Fallback name="Find object">
                  <RetryUntilSuccessful name="Look" num_attempts="$(tree.perceive_attempts)">
                    <Perceive name="Perceive"
                              object_name="{object_name}" frame="{frame}" observation="{observation}"/>
                  </RetryUntilSuccessful>
                  <LookWhereDropped name="Look where it fell" object_name="{object_name}"
                                    carry_drops="{carry_drops}" frame="{frame}" observation="{observation}"/>
                </Fallback>
                <!-- an object the view cut at the image border gets a second look from further back -->
                <FrameObject name="Frame object"
                             object_name="{object_name}" frame="{frame}" observation="{observation}"/>
                <SubTree ID="GroundRegions" _autoremap="true"/>
                <SelectGrasp name="Select grasp"
                             observation="{observation}" regions="{regions}"
                             missed_grasps="{missed_grasps}" ranking="{ranking}"
                             grasp_cursor="{grasp_cursor}" grasp_attempts="{grasp_attempts}"
                             grasp_source="{grasp_source}" grasp_candidates="{grasp_candidates}"/>
                <RetryUntilSuccessful name="Grasp and lift" num_attempts="$(tree.grasp_attempts)">
                  <Sequence name="Try grasp">
                    <PlanGrasp name="Plan grasp"
                               ranking="{ranking}" observation="{observation}"
                               grasp_plan="{grasp_plan}"
                               grasp_cursor="{grasp_cursor}" grasp_attempts="{grasp_attempts}"/>
                    <ExecuteGrasp name="Execute grasp"
                                  grasp_plan="{grasp_plan}" grasp_attempts="{grasp_attempts}"
                                  observation="{observation}" missed_grasps="{missed_grasps}"/>
                    <VerifyHeld name="Verify held"
                                grasp_attempts="{grasp_attempts}" grasp_plan="{grasp_plan}"
                                ranking="{ranking}" observation="{observation}"
                                missed_grasps="{missed_grasps}" grasp_cursor="{grasp_cursor}"/>
                  </Sequence>
                </RetryUntilSuccessful>
              </Sequence>
            </RetryUntilSuccessful>
            <TrackHuman name="Track human" person="{person}"/>
            <!-- another handover pose only after no collision-free carry reached the last -->
            <RetryUntilSuccessful name="Serve" num_attempts="$(tree.serve_attempts)">
              <Sequence name="Pose and carry">
                <MayServe name="May serve"
                          grasp_plan="{grasp_plan}" refused_targets="{refused_targets}"/>
                <ComputeHandoverPose name="Compute handover pose"
                                     person="{person}" regions="{regions}"
                                     grasp_plan="{grasp_plan}" observation="{observation}"
                                     refused_targets="{refused_targets}" target="{target}"/>
                <Deliver name="Deliver"
                         target="{target}" observation="{observation}"
                         grasp_plan="{grasp_plan}" person="{person}" delivery="{delivery}"
                         carry="{carry}" carry_drops="{carry_drops}"
                         refused_targets="{refused_targets}"/>
              </Sequence>
            </RetryUntilSuccessful>
          </Sequence>
        </RetryUntilSuccessful>
        <ReleaseOnPull name="Release on pull" target="{target}" delivery="{delivery}"
                       release="{release}"/>
        <Retreat name="Retreat" retreat="{retreat}"/>
      </Sequence>
      <!-- keep whatever is held, retreat to the observation pose -->
      <Sequence name="Safe abort">
        <Retreat name="Retreat holding" retreat="{retreat}"/>
      </Sequence>
    </Fallback>
  </BehaviorTree>

  <!-- The numbered grid prompt, then a grounder's cells, then the region clouds. -->
  <BehaviorTree ID="GroundRegions">
    <Sequence name="Ground regions">
      <MakePrompt name="Make prompt"
                  observation="{observation}" prompt="{prompt}"
                  grounding_attempts="{grounding_attempts}"/>
      <Switch2 name="Choose grounder" variable="$(grounder)" case_1="vlm" case_2="oracle">
        <SubTree ID="NameRegionsVLM" _autoremap="true"/>
        <SubTree ID="NameRegionsOracle" _autoremap="true"/>
        <SubTree ID="NameRegionsGeometric" _autoremap="true"/>
      </Switch2>
    </Sequence>
  </BehaviorTree>

  <BehaviorTree ID="NameRegionsVLM">
    <Fallback name="Name regions">
      <RetryUntilSuccessful name="Ask VLM" num_attempts="$(vlm.attempts)">
        <Timeout name="VLM timeout" msec="$(vlm.timeout_msec)">
          <QueryVLM name="Query VLM"
                    observation="{observation}" prompt="{prompt}" object_name="{object_name}"
                    grounding_attempts="{grounding_attempts}" regions="{regions}"/>
        </Timeout>
      </RetryUntilSuccessful>
      <GroundWith name="Geometric grounder" grounder="geometric"
                  observation="{observation}" prompt="{prompt}"
                  grounding_attempts="{grounding_attempts}" regions="{regions}"/>
    </Fallback>
  </BehaviorTree>

  <BehaviorTree ID="NameRegionsOracle">
    <Fallback name="Name regions">
      <GroundWith name="Oracle grounder" grounder="oracle"
                  observation="{observation}" prompt="{prompt}"
                  grounding_attempts="{grounding_attempts}" regions="{regions}"/>
    </Fallback>
  </BehaviorTree>

  <BehaviorTree ID="NameRegionsGeometric">
    <Fallback name="Name regions">
      <GroundWith name="Geometric grounder" grounder="geometric"
                  observation="{observation}" prompt="{prompt}"
                  grounding_attempts="{grounding_attempts}" regions="{regions}"/>
    </Fallback>
  </BehaviorTree>

  <!-- The project's leaves and their ports, for Groot2 (trees/registry.py; the checker
       compares this section with it, and tree_to_xml writes it). -->
  <TreeNodesModel>
    <Action ID="Perceive">
      <input_port name="object_name" type="str">the requested object's class name</input_port>
      <output_port name="frame" type="RGBDFrame">the frame perceive used</output_port>
      <output_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</output_port>
    </Action>
    <Action ID="LookWhereDropped">
      <input_port name="object_name" type="str">the requested object's class name</input_port>
      <input_port name="carry_drops" type="tuple[CarryDrop, ...]">carries the object slipped out of the fingers in, no person holding it (each lets one more fetch start)</input_port>
      <output_port name="frame" type="RGBDFrame">the frame perceive used</output_port>
      <output_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</output_port>
    </Action>
    <Action ID="FrameObject">
      <input_port name="object_name" type="str">the requested object's class name</input_port>
      <inout_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</inout_port>
      <output_port name="frame" type="RGBDFrame">the frame perceive used</output_port>
    </Action>
    <Action ID="MakePrompt">
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <output_port name="prompt" type="VisualPrompt">the numbered grid image shown to the grounder</output_port>
      <output_port name="grounding_attempts" type="tuple[GroundingAttempt, ...]">every grounder asked, in order, with why it failed</output_port>
    </Action>
    <Action ID="QueryVLM">
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <input_port name="prompt" type="VisualPrompt">the numbered grid image shown to the grounder</input_port>
      <input_port name="object_name" type="str">the requested object's class name</input_port>
      <inout_port name="grounding_attempts" type="tuple[GroundingAttempt, ...]">every grounder asked, in order, with why it failed</inout_port>
      <output_port name="regions" type="Regions">cells, masks and world-frame clouds of both regions</output_port>
    </Action>
    <Action ID="GroundWith">
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <input_port name="prompt" type="VisualPrompt">the numbered grid image shown to the grounder</input_port>
      <inout_port name="grounding_attempts" type="tuple[GroundingAttempt, ...]">every grounder asked, in order, with why it failed</inout_port>
      <output_port name="regions" type="Regions">cells, masks and world-frame clouds of both regions</output_port>
      <input_port name="grounder" type="std::string">the offline grounder: oracle, geometric</input_port>
    </Action>
    <Action ID="SelectGrasp">
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <input_port name="regions" type="Regions">cells, masks and world-frame clouds of both regions</input_port>
      <input_port name="missed_grasps" type="tuple[MissedGrasp, ...]">grasps that closed on nothing or whose approach was blocked, skipped (with their near twins) by every later look</input_port>
      <output_port name="ranking" type="GraspRanking">robot-region grasps, best first</output_port>
      <output_port name="grasp_cursor" type="int">next index into the ranking for plan-grasp</output_port>
      <output_port name="grasp_attempts" type="tuple[GraspAttempt, ...]">every grasp tried, with why it failed</output_port>
      <output_port name="grasp_source" type="GraspSource">the grasp back end asked for, the one used, why, and its wall s</output_port>
      <output_port name="grasp_candidates" type="list[Grasp]">the candidates ranked (the ranking's indices refer to it)</output_port>
    </Action>
    <Action ID="PlanGrasp">
      <input_port name="ranking" type="GraspRanking">robot-region grasps, best first</input_port>
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <output_port name="grasp_plan" type="GraspPlan">the chosen grasp and its three trajectories</output_port>
      <output_port name="grasp_cursor" type="int">next index into the ranking for plan-grasp</output_port>
      <output_port name="grasp_attempts" type="tuple[GraspAttempt, ...]">every grasp tried, with why it failed</output_port>
    </Action>
    <Action ID="ExecuteGrasp">
      <input_port name="grasp_plan" type="GraspPlan">the chosen grasp and its three trajectories</input_port>
      <inout_port name="grasp_attempts" type="tuple[GraspAttempt, ...]">every grasp tried, with why it failed</inout_port>
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <inout_port name="missed_grasps" type="tuple[MissedGrasp, ...]">grasps that closed on nothing or whose approach was blocked, skipped (with their near twins) by every later look</inout_port>
    </Action>
    <Action ID="VerifyHeld">
      <inout_port name="grasp_attempts" type="tuple[GraspAttempt, ...]">every grasp tried, with why it failed</inout_port>
      <input_port name="grasp_plan" type="GraspPlan">the chosen grasp and its three trajectories</input_port>
      <input_port name="ranking" type="GraspRanking">robot-region grasps, best first</input_port>
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <inout_port name="missed_grasps" type="tuple[MissedGrasp, ...]">grasps that closed on nothing or whose approach was blocked, skipped (with their near twins) by every later look</inout_port>
      <output_port name="grasp_cursor" type="int">next index into the ranking for plan-grasp</output_port>
    </Action>
    <Action ID="TrackHuman">
      <output_port name="person" type="HumanKeypoints">the latest tracked person</output_port>
    </Action>
    <Action ID="MayServe">
      <input_port name="grasp_plan" type="GraspPlan">the chosen grasp and its three trajectories</input_port>
      <input_port name="refused_targets" type="tuple[RefusedTarget, ...]">handover poses no collision-free carry reached (the next pose search keeps clear of them)</input_port>
    </Action>
    <Action ID="ComputeHandoverPose">
      <input_port name="person" type="HumanKeypoints">the latest tracked person</input_port>
      <input_port name="regions" type="Regions">cells, masks and world-frame clouds of both regions</input_port>
      <input_port name="grasp_plan" type="GraspPlan">the chosen grasp and its three trajectories</input_port>
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <input_port name="refused_targets" type="tuple[RefusedTarget, ...]">handover poses no collision-free carry reached (the next pose search keeps clear of them)</input_port>
      <output_port name="target" type="HandoverTarget">the handover pose (moved with the hand during deliver)</output_port>
    </Action>
    <Action ID="Deliver">
      <inout_port name="target" type="HandoverTarget">the handover pose (moved with the hand during deliver)</inout_port>
      <input_port name="observation" type="ObjectObservation">mask, box and world-frame cloud of the object</input_port>
      <input_port name="grasp_plan" type="GraspPlan">the chosen grasp and its three trajectories</input_port>
      <input_port name="person" type="HumanKeypoints">the latest tracked person</input_port>
      <inout_port name="carry_drops" type="tuple[CarryDrop, ...]">carries the object slipped out of the fingers in, no person holding it (each lets one more fetch start)</inout_port>
      <inout_port name="refused_targets" type="tuple[RefusedTarget, ...]">handover poses no collision-free carry reached (the next pose search keeps clear of them)</inout_port>
      <output_port name="delivery" type="Delivery">re-targets, goals skipped and why, largest shift, a hold on the way</output_port>
      <output_port name="carry" type="JointTrajectory">the delivery's latest plan (the carry, then each re-target)</output_port>
    </Action>
    <Action ID="MayFetch">
      <input_port name="carry_drops" type="tuple[CarryDrop, ...]">carries the object slipped out of the fingers in, no person holding it (each lets one more fetch start)</input_port>
    </Action>
    <Action ID="ReleaseOnPull">
      <input_port name="target" type="HandoverTarget">the handover pose (moved with the hand during deliver)</input_port>
      <input_port name="delivery" type="Delivery">re-targets, goals skipped and why, largest shift, a hold on the way</input_port>
      <output_port name="release" type="Release">baseline, peak pull, when the gripper opened or why it did not</output_port>
    </Action>
    <Action ID="Retreat">
      <output_port name="retreat" type="RetreatOutcome">whether the arm got home, or why it stayed where it was</output_port>
      <input_port name="back_off" type="double" default="0.08">m, along the tool axis away from the object, before going home</input_port>
    </Action>
  </TreeNodesModel>

</root>
