"""Ray-side work: plan chunks of test grasps and write Arrow shards."""
