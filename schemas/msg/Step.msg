# The instant a step's observation is taken. Each camera's frame nearest to
# header.stamp (within the reader's tolerance) belongs to this step.
std_msgs/Header header
uint32 index
