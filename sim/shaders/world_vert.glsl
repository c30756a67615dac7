#version 330
// Shared by the camera and radar passes. Static geometry is in world coordinates (in_actor < 0);
// an actor's vertices are in its own frame and move with its pose, row in_actor of u_actors.
uniform mat4 u_viewproj;        // optical-frame projection times T_optical_world
uniform sampler2D u_actors;     // RGBA32F, 4 x A: texel (j, a) is column j of T_world_actor a
uniform mat4 u_sensor_world;    // T_sensor_world: REP-103 sensor coordinates, for the radar pass
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
in vec3 in_tint;
in float in_layer;
in int in_id;
in int in_actor;
out vec3 v_world;
out vec3 v_sensor;
out vec3 v_normal;
out vec2 v_uv;
out vec3 v_tint;
flat out float v_layer;
flat out int v_id;
void main() {
    mat4 model = mat4(1.0);
    if (in_actor >= 0) {
        model = mat4(texelFetch(u_actors, ivec2(0, in_actor), 0),
                     texelFetch(u_actors, ivec2(1, in_actor), 0),
                     texelFetch(u_actors, ivec2(2, in_actor), 0),
                     texelFetch(u_actors, ivec2(3, in_actor), 0));
    }
    vec4 world = model * vec4(in_pos, 1.0);
    v_world = world.xyz;
    v_sensor = (u_sensor_world * world).xyz;
    v_normal = mat3(model) * in_normal;
    v_uv = in_uv;
    v_tint = in_tint;
    v_layer = in_layer;
    v_id = in_id;
    gl_Position = u_viewproj * world;
}
