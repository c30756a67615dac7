#version 330
// Radar visibility pass: for every pixel the nearest surface's position in sensor (REP-103)
// coordinates, the cosine of its incidence angle, and its instance id.
in vec3 v_world;
in vec3 v_sensor;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_tint;
flat in float v_layer;
flat in int v_id;
uniform mat4 u_sensor_world;
layout(location = 0) out vec4 f_point;
layout(location = 1) out int f_id;
void main() {
    vec3 n = normalize(mat3(u_sensor_world) * v_normal);
    float c = abs(dot(n, normalize(v_sensor)));
    f_point = vec4(v_sensor, c);
    f_id = v_id;
}
